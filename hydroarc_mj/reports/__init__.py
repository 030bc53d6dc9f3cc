"""Results as a reader sees them: summary tables, the paper's findings claim by claim, the study's
figures and the sweep report. Reads results; runs nothing."""
