"""Kinematic retargeting of `HumanMotion` clips to a robot (see docs/retargeting.md)."""
