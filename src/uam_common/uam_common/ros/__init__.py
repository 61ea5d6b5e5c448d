"""Helpers of the node shells (rclpy): run_node, parameters, inputs, diagnostics, messages, QoS."""
