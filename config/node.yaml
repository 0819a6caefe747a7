# Parameters of surgical_cut_node: surgical_cut_node --ros-args --params-file config/node.yaml
# Every key and its meaning is listed in README.md ("ROS interface").
surgical_cut:
  ros__parameters:
    device: auto              # auto | cpu | cuda:N
    frame_rate: 60.0          # [Hz]
    frame_clock: wall         # wall | stamps (frames by the poses' stamps: exact replays)
    frame_id: tissue
    pose_topic: tool/measured_cp
    pose_type: PoseStamped    # PoseStamped | TransformStamped
    pose_frame_id: ""         # frame the poses are in; "" = frame_id
    pose_frame_transform: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # pose of pose_frame_id in frame_id
    stale_timeout: 0.25       # [s] without a pose: the stream is stale, the tool held
    wrench_topic: tool/servo_cf
    wrench_rate: 0.0          # [Hz]; 0 = one wrench per accepted pose
    surface_topic: tissue/surface
    mesh_topic: tissue/mesh
    quaternion_tolerance: 0.01
    diagnostics_period: 1.0   # [s]
