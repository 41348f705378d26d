"""The bag tools: MCAP bags of ROS messages, synthetic recordings, live playback, offline replay
and scoring, `partmotion-bag`."""
