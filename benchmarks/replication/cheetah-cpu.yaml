# The CPU-scale replication of the paper's comparisons on cheetah-run (docs/reproduce.md).
# Run from the repository root:
#   forge experiment --spec benchmarks/replication/cheetah-cpu.yaml --prior src/forge/data/priors/cheetah-quickstart-v2 --out EXP
# Cells run in this order; a killed experiment continues with `forge experiment resume EXP`.
# Or in pieces, each with the parallelism that suits it (the cells are configured the same), pooled
# into one page at the end (benchmarks/RESULTS.md records it run this way):
#   P=src/forge/data/priors/cheetah-quickstart-v2; S=benchmarks/replication/cheetah-cpu.yaml
#   forge experiment --spec $S --prior $P --methods inherit-only,forge-elite --out EXP-a
#   forge experiment --spec $S --prior $P --methods human --cell-workers 2 --set executor.kind=serial --out EXP-human
#   forge experiment --spec $S --prior $P --methods revolve-10x --out EXP-10x
#   forge experiment --spec $S --prior $P --methods forge-island,revolve-auto,prior-only --out EXP-b
#   forge report EXP-a EXP-human EXP-10x EXP-b --out cheetah-cpu.html
task: cheetah-run
designer: mutate
methods:
  - forge-island
  - revolve-auto
  - prior-only
  - inherit-only
  - forge-elite
  - human=revolve-auto        # SB3 SAC on Gymnasium's own reward, as many env steps as a whole FORGE run
  - revolve-10x=revolve-auto  # REvolve-auto at 10x the per-individual budget (the paper's ratio)
seeds: 0-2
settings:
  # the quickstart's settings: 3 generations x 4 individuals x 5000 env steps, two islands of 4
  - generations=3
  - population=4
  - islands=2
  - capacity=4
  - budget=5000
  - adapt.eval_episodes=2
  - executor.kind=ray
  # the FORGE learner's settings the recorded cells ran with (the cpu preset of 2026-12-16; the preset
  # has since updated the actor at every step on minibatches of 128), so resumed cells stay comparable
  - adapt.actor_delay=2
  - adapt.batch_size=256
  # the human reference: one individual, the env's reward, 90K steps = 30K pretraining + 12 x 5K
  - human:designer=scripted
  - human:reward_files=[benchmarks/replication/gym_reward.py]
  - human:generations=1
  - human:population=1
  - human:islands=1
  - human:budget=90000
  - revolve-10x:budget=50000
