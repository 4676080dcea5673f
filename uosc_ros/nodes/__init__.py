"""Thin rclpy nodes: convert messages to arrays, make one core call, convert back."""
