"""The optional ROS 2 face: our topics as rmw_zenoh (ros2/rmw_zenoh, docs/design.md) would put them on zenoh.

`graph` names things (topic key expressions, liveliness tokens, QoS, GIDs, the attachment); `messages` builds
ROS 2 messages and serializes them to CDR with rosbags; `node` publishes them off the caller's thread;
`target_input` takes a target pose from a ROS 2 topic, validated. `robot` and `coordinator` say what each of
our processes publishes; `settings` is the `[ros2]` table. Beyond `settings` (and `graph`, which it uses),
nothing here is imported unless `[ros2] enabled = true` or the recording asks for ROS 2 schemas.
"""
