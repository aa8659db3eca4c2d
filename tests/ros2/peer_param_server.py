#!/usr/bin/env python3
"""rclpy node serving a few parameters, to test peer_params.py without the Rust nodes.

Node --name (default /param_target) declares
  gain: double 1.5 (range 0..100; the validator also rejects gain <= 0 with a reason),
  label: string "paper", enabled: bool true, limits: double array [-5.0, 5.0],
  steps: integer 10000 (read only),
and serves the standard rcl_interfaces parameter services. It prints READY on
stdout once they exist and exits after --timeout seconds (default 60) or on
SIGINT/SIGTERM.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=158 python3 tests/ros2/peer_param_server.py &
    ROS_DOMAIN_ID=158 python3 tests/ros2/peer_params.py --node /param_target --set gain -1.0
"""

import argparse
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--name", default="param_target", help="node name (default param_target)")
    ap.add_argument("--timeout", type=float, default=60.0, help="exit after this many seconds (default 60)")
    args = ap.parse_args()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult

    rclpy.init()
    node = rclpy.create_node(args.name.lstrip("/"))
    node.declare_parameter("gain", 1.5, ParameterDescriptor(
        description="controller gain", floating_point_range=[FloatingPointRange(from_value=0.0, to_value=100.0)]))
    node.declare_parameter("label", "paper")
    node.declare_parameter("enabled", True)
    node.declare_parameter("limits", [-5.0, 5.0])
    node.declare_parameter("steps", 10000, ParameterDescriptor(read_only=True, description="K"))

    def validate(params):
        for p in params:
            if p.name == "gain" and isinstance(p.value, (int, float)) and p.value <= 0:
                return SetParametersResult(successful=False, reason=f"gain must be > 0, got {p.value}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    print("READY", flush=True)
    end = time.monotonic() + args.timeout
    try:
        while rclpy.ok() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(f"peer_param_server: final {[(p.name, p.value) for p in node._parameters.values()]}", file=sys.stderr)
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
