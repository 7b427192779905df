# Seed 000 §4.4: the time-cost of picking one object when a failure happens, with the
# three-phase failure detection and recovery (handling on) and without it (off: the
# pick-and-place is carried to the end and the object picked again after a new survey).
# The five failure kinds of seed 000 §4.3, injected physically at the first attempt;
# 20 trials each, as in the paper. A slip comes from physics alone: the heavy cuboid
# needs about 6 N and the first grasp has 4 N.
#
#   pickfsm campaign run campaigns/seed000_failure_handling.yaml --out runs/seed000 --workers 2
#   pickfsm campaign report runs/seed000
version: 1
name: seed000-failure-handling
description: Five failure kinds x handling on/off x 20 trials, one object each (seed 000 §4.4).
mission: missions/one_object.yaml
seed: 0
trials: 20
timeout_s: 900
report: seed000_failure_handling
factors:
  failure:
    levels:
      displace:      # phase 1: pushed while the hand approaches
        scenario:
          random_bolts: {count: 1, categories: [M8x40], placement: horizontal}
          failures: [{kind: displace, attempt: 1, after_s: 1.0, offset_m: [0.06, 0.0]}]
      squeeze_out:   # phase 2: shoved out by the closing fingers
        scenario:
          random_bolts: {count: 1, categories: [M10x50], placement: horizontal}
          failures: [{kind: squeeze_out, attempt: 1}]
      pop_out:       # phase 2: pinched, then popped away
        scenario:
          random_bolts: {count: 1, categories: [M10x50], placement: horizontal}
          failures: [{kind: pop_out, attempt: 1}]
      slip:          # phase 3: too little force for the part's weight
        scenario:
          parts:
            - {shape: cuboid, category: cuboid, position_m: [0.50, -0.02], size_m: [0.05, 0.03, 0.03],
               mass_kg: 0.6, friction: 0.5}
      drop:          # phase 3: knocked out of the hand on the way to the bin
        scenario:
          random_bolts: {count: 1, categories: [M8x40], placement: horizontal}
          failures: [{kind: drop, attempt: 1, after_s: 0.8}]
  handling:
    key: monitors.handling
    levels: [true, false]
# Both pipelines see the same scenes: a trial's seed does not depend on `handling`.
paired: [handling]
quick: {trials: 1}
