rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    dexrl.episode_id: '1'
    dexrl.episode_return: '-1.6291097977866635'
    dexrl.policy_id: it0
    dexrl.reason: '4'
    dexrl.reason_text: timeout
    dexrl.run: reference_run
    dexrl.steps: '20'
  duration:
    nanoseconds: 190003000
  files:
  - duration:
      nanoseconds: 190003000
    message_count: 101
    path: episode_000001.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000001000000000
  message_count: 101
  relative_file_paths:
  - episode_000001.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000001000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 20
    topic_metadata:
      name: /tactile
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/BioTacArray
      type_description_hash: 
        RIHS01_34ca956cc3af66f6249d89b0793ff95017fde08033c29b0488eb80438ebbca1b
  - message_count: 20
    topic_metadata:
      name: /fingertips
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/FingertipState
      type_description_hash: 
        RIHS01_973c0c89a9b4953b453d6fcbbb77dda8671289e69ee5771b6a42bbd5fadfcdf9
  - message_count: 20
    topic_metadata:
      name: /joint_states
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 19
    topic_metadata:
      name: /command
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/FingertipCommand
      type_description_hash: 
        RIHS01_90f50e98d220b32c718612d62e3984aef2c6eaab06e694aacc6d35051f04c744
  - message_count: 20
    topic_metadata:
      name: /task_state
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 10000
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/TaskState
      type_description_hash: 
        RIHS01_e3a405a2437a66145297ea614e48391d58ed56c0cc66b051d42df3d359c36280
  - message_count: 1
    topic_metadata:
      name: /safety/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/SafetyStatus
      type_description_hash: 
        RIHS01_3bfe429d83e60fee55d214204800ea646a4bc319e21801eb7aaedc0cc61ca66f
  - message_count: 1
    topic_metadata:
      name: /policy
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: system_default
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: dexrl_msgs/msg/PolicyParams
      type_description_hash: 
        RIHS01_16d3d7bb37d5bd352009a7920f8336823a5ca3589723a95d13facb4bd4ccadb4
  version: 9
