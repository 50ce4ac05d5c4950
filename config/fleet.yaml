# A fleet on one machine: `dexrl launch config/fleet.yaml [--hands N]` starts N hands -- driver,
# safety monitor, collector and executor of config/graph.yaml in namespaces /hand1../handN -- and
# one learner in /fleet that learns from all of them (dexrl_ros/fleetlaunch.py, docs/graph.md
# "Fleet"). On several machines, start a part per machine with --only (README: "Several hands,
# other hosts"): `--only learner` on one, `--only hand2` on another.
fleet:
  graph: config/graph.yaml       # one hand's nodes and the learner, with their parameter files
  hands: 2
  learner: learner               # runs once, in /fleet: policy, learner/progress, episode_samples
  hand_namespace: /hand{i}       # {i} = 1..N; the hand's name in episode keys is "hand{i}"
  per_hand:                      # what differs per hand: {i} its number (1..N), {n} the number of
                                 # hands, or an integer expression of them ({2000//n}); files are
                                 # per hand, so that hands sharing a machine never share one
    hand_driver:
      seed: "{i}"
    policy_executor:
      seed: "{i}"
      reset_seed: "{i}000"
      episode_id_file: bags/hand{i}/policy_executor_episode_id.json
      # the thesis's cycle for the whole fleet: each hand collects its share of an iteration
      # ({n} hands, the learner's 2000 samples per iteration), then waits for the new policy.
      # Without the wait, hands sharing a machine starve the learner (15 s iterations, 2/3 of
      # the samples drawn from an old policy: docs/graph.md "Fleet"). A hand that is missing
      # (partition, crash) delays an iteration by at most policy_wait_timeout: then the others
      # go on under the same policy and make up its share.
      samples_per_policy: "{2000//n}"
      policy_wait_timeout: 5.0
    sample_collector:
      output_dir: bags/hand{i}   # bags/hand{i}/episodes/episode_<id>/, keys hand{i}/episodes/episode_<id>
      run_name: episodes
