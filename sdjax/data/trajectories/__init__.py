"""KITTI odometry ground-truth poses (package data; see README.md here)."""
