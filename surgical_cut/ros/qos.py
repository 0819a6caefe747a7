"""QoS profiles of the ROS interface (DESIGN.md), shared by the node and its clients."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: tool/measured_cp in: best effort, as haptic drivers publish. Keep last 50, not the 10 first
#: planned: every pose between two frames feeds the blade sweep, and at 1 kHz a depth of 10
#: lost about 30% of poses whenever the node's core was busy for over 10 ms (seen on the
#: 2-core CI machine); 50 ms is three frames at 60 Hz.
POSE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)

#: tissue/surface and tissue/mesh out: the latest surface, also for late joiners (RViz).
SURFACE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: /diagnostics, as diagnostic_aggregator expects it (the rclpy default profile).
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)

#: What the fake tool publishes with: reliable matches best-effort and reliable subscribers.
FAKE_TOOL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
