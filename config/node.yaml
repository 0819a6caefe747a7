# Parameters of surgical_cut_node: surgical_cut_node --ros-args --params-file config/node.yaml
# Every key and its meaning is listed in README.md ("ROS interface").
surgical_cut:
  ros__parameters:
    device: auto              # auto | cpu | cuda:N
    frame_rate: 60.0          # [Hz]
    frame_id: tissue
    pose_topic: tool/measured_cp
    surface_topic: tissue/surface
    mesh_topic: tissue/mesh
    quaternion_tolerance: 0.01
    diagnostics_period: 1.0   # [s]
