# A small campaign in the fake cell: 2 failure kinds x 2 selectors x 3 trials.
version: 1
name: fake-campaign
mission: fake_mission.yaml
seed: 7
trials: 3
timeout_s: 60
factors:
  failure:
    levels:
      none: {}
      drop: {scenario.failures: [{kind: drop, attempt: 1, after_s: 0.6}]}
  selector:
    key: components.selector.name
    levels: [optimization, random]
paired: [selector]
quick: {trials: 1, levels: {selector: [optimization]}}
