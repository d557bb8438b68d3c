"""A PD controller node for pcac_ros's plant (docs/your_controller.md): plain rclpy, no pcac_ros.

    python3 pd_controller.py --ros-args --params-file config/your_scenario.yaml -p kp:=0.5
"""
import json

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String

DATA = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PDController(Node):
    def __init__(self):
        super().__init__("pd_controller")
        self.kp = self.declare_parameter("kp", 0.5).value
        self.kd = self.declare_parameter("kd", 0.05).value
        self.ts = self.declare_parameter("sample_interval", 0.25).value
        self.y_prev, self.done, self.last_ready = None, False, None
        # relative names: -r __ns:=/robot1 moves them with the rest of the graph
        self.pub_u = self.create_publisher(Float64, "pcac/u", DATA)
        self.sub_y = self.create_subscription(Float64, "pcac/y", self.on_y, DATA)
        self.create_subscription(String, "pcac/stats", self.on_stats, LATCHED)
        self.pub_ready = self.create_publisher(String, "pcac/ready", LATCHED)

    def announce(self):
        # the plant starts once both sides of u and y are matched (else: a 3 s grace)
        matched = {f"pub:{self.pub_u.topic_name}": self.pub_u.get_subscription_count(),
                   f"sub:{self.sub_y.topic_name}": self.sub_y.get_publisher_count()}
        if matched != self.last_ready:
            self.last_ready = matched
            self.pub_ready.publish(String(data=json.dumps(
                {"node": self.get_name(), "role": "controller", "matched": matched})))

    def on_y(self, msg):
        # answer y_k with u_{k+1}: exactly one message per sample, in order
        dy = 0.0 if self.y_prev is None else (msg.data - self.y_prev) / self.ts
        self.y_prev = msg.data
        self.pub_u.publish(Float64(data=-(self.kp * msg.data + self.kd * dy)))

    def on_stats(self, msg):
        info = json.loads(msg.data)
        if info.get("node") == "plant_sim" and info.get("event") in ("end", "abort", "stopped"):
            self.done = True


def main():
    rclpy.init()
    node = PDController()
    try:
        while rclpy.ok() and not node.done:
            node.announce()
            rclpy.spin_once(node, timeout_sec=0.02)
        # the recorder may still be behind: let it acknowledge every u before we leave
        node.pub_u.wait_for_all_acked(Duration(seconds=5))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C: the plant's end-of-run message is not needed to stop
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
