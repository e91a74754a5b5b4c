"""Cobot IK Studio's live app: one session of the controller, its 3D tuning page and its HTTP API."""
