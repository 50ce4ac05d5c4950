# bag_replay: plays recorded bags back onto their topics.
/**/bag_replay:  # any namespace: -r __ns:=/hand1 plays a bag into hand 1's namespace
  ros__parameters:
    bag: ""                  # required: bag folder, run folder, .mcap or .db3 (e.g. -p bag:=bags/run_x)
    rate: 1.0                # 0.0: as fast as possible
    start_offset: 0.0        # [s] skipped at the start
    loop: false
    topics: ""               # comma-separated; empty: all recorded topics
    remap: ""                # e.g. "/tactile:=/replay/tactile,/task_state:=/replay/task_state"
    wait_for_subscribers: 0  # wait for this many subscribers on every played topic before playing
    wait_timeout: 10.0
