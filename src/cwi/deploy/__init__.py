"""Deployment: ONNX export (`export`); sim2sim and teleoperation to come (docs: README)."""
