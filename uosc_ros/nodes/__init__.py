"""Thin rclpy nodes: convert messages to arrays, call the stack (the controller: two calls per
joint state, docs/architecture.md), convert back."""
