"""Test doubles: stand-ins for the learner and the designer that run the whole loop in seconds.

:mod:`forge.testing.synthetic` holds a synthetic trainer (its fitness a known function of the reward's
weight and the inherited skill, its cost a chosen amount of CPU work) and a designer that writes such
rewards. The test suite, the benchmarks of the loop and ``--designer synthetic`` dry runs use them;
no result they give is a learning result.
"""
