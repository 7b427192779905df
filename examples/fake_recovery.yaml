# Every failure of seed 000, injected once and caught by its detection phase,
# in the fake cell; every recovery edge is taken and all four objects end in
# their bins.
#
#   pickfsm run examples/fake_recovery.yaml --trace trace.jsonl --summary summary.json
version: 1
name: fake-recovery
description: Three-phase failure detection and recovery, fake cell.
cell: ../configs/fake_cell.yaml

scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06], size_m: [0.040, 0.012, 0.012]}
    - {category: M8, position_m: [0.52, -0.05], yaw_rad: 0.6, size_m: [0.050, 0.016, 0.016]}
    - {category: cuboid, position_m: [0.46, 0.10], size_m: [0.050, 0.030, 0.030], hold_force_n: 6.0}
    - {category: M6, position_m: [0.36, -0.08], yaw_rad: 1.2, size_m: [0.040, 0.012, 0.012]}
  failures:
    # Phase 1: nudged while the hand approaches -> moved -> Relocate -> found again.
    - {kind: displace, attempt: 1, after_s: 0.5, offset_m: [0.035, 0.0]}
    # Phase 2: squeezed out between the fingers -> full closure without contact.
    - {kind: squeeze_out, attempt: 2, offset_m: [0.0, 0.03]}
    # Phase 2: pinched, then it slides out slowly -> fused cue: μ* > μ0.
    - {kind: pop_out, attempt: 3, after_s: 0.1, over_s: 0.2, offset_m: [0.06, 0.0]}
    # Phase 2: pinched, then popped away at once -> contact loss while grasping.
    - {kind: pop_out, attempt: 5, after_s: 0.1, offset_m: [0.03, 0.0]}
    # Phase 1: pushed out of the close-range view during the descent -> lost -> Reset.
    - {kind: displace, attempt: 7, after_s: 1.6, offset_m: [0.0, -0.12]}
    # Phase 1: pushed beyond the search radius -> moved -> not found nearby -> Reset.
    - {kind: displace, attempt: 9, after_s: 0.5, offset_m: [-0.10, 0.0]}
    # Phase 3: a knock drops a part on its way to the bin -> Relocate and retry.
    - {kind: drop, attempt: 3, after_s: 0.6}
    # Phase 3 also: the heavy cuboid slips at 4 N (hold_force_n 6) -> retried at 8 N.

bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
  large_bolts: {position_m: [0.15, -0.42, 0.0], categories: [M8]}
  parts:       {position_m: [0.75, 0.42, 0.0], categories: [cuboid]}

retries: {relocate: 5, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
monitors: {relocate_radius_m: 0.06}
limits: {max_sim_time_s: 600, tick_s: 0.01}
