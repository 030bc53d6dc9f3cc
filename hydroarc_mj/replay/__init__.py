"""Runs to look at: Rerun recordings, offscreen renders of the arm and screenshots of the viewer."""
