"""End to end (issue 7): RGB-D capture(s) -> detections -> refined shape, appearance, pose, size -> files."""
