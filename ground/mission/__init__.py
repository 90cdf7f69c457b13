"""Orchestration: the 50 Hz session loop that ties video, pose, links and the operator
together, and the figures drawn from its record."""
