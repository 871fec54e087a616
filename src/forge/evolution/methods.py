"""The methods of the paper as data: one loop runs them all, the method only decides

* which learner trains a child (our SF fine-tuner or SB3 SAC),
* which checkpoint a child starts from (its policy parent's, or none: π0 / a fresh SAC),
* whether there is one population or several islands (and whose policy a child inherits),
* whether the designer is shown fitness values.
"""

from __future__ import annotations

from dataclasses import dataclass

from forge.errors import ConfigError


@dataclass(frozen=True)
class Method:
    name: str
    learner: str  # forge.adapt.candidate.SF_LEARNER or SAC_LEARNER, spelt out: importing forge.adapt loads torch
    inherit: bool  # children start from the policy parent's checkpoint (else init=None)
    uses_prior: bool  # the learner needs the skill prior (φ, π0, ψ, buffer)
    single_population: bool  # forge-elite: one island, every child inherits the global best
    show_fitness: bool  # no-fitness: the designer never sees fitness values
    description: str


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("forge-island", "forge-sf", True, True, False, True,
               "islands; each child fine-tunes the fittest of its sampled parents (the default)"),
        Method("forge-elite", "forge-sf", True, True, True, True,
               "one population; every child fine-tunes the globally fittest policy"),
        Method("revolve-auto", "sb3-sac", False, False, False, True,
               "islands; SB3 SAC trained from scratch for every reward (REvolve-auto baseline)"),
        Method("inherit-only", "sb3-sac", True, False, False, True,
               "islands; SB3 SAC continued from the parent's SAC checkpoint, no skill prior"),
        Method("prior-only", "forge-sf", False, True, False, True,
               "islands; every child fine-tunes from π0, nothing is inherited"),
        Method("no-fitness", "forge-sf", True, True, False, False,
               "as forge-island, but the designer never sees fitness values"),
    )
}
DEFAULT_METHOD = "forge-island"


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}") from None

