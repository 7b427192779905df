# Seed 001 Table 6: four target-selection strategies in multi-bolt scenes. 100 scenes, 25
# each with 3, 4, 5 and 6 visible bolts, three grasp attempts (targets) per scene, every
# strategy on the same scenes (`paired`): 300 attempts per strategy, as in the paper.
#
#   pickfsm campaign run campaigns/seed001_table6.yaml --out runs/table6 --workers 2
#   pickfsm campaign report runs/table6
version: 1
name: seed001-table6
description: Target selection in multi-bolt scenes (seed 001 Table 6).
mission: missions/multi_bolt.yaml
seed: 0
trials: 25
timeout_s: 900
report: seed001_table6
factors:
  visible_bolts:
    key: scenario.random_bolts.count
    levels: [3, 4, 5, 6]
  selector:
    key: components.selector.name
    levels: [optimization, random, confidence, nearest]
paired: [selector]
quick: {trials: 1}
