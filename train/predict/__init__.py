"""Inference on a user's persons and videos: predictions, body parameters, tracks, motion files, overlays."""
