"""Experiments built on the pipeline (expert success now; the white-box/transfer study later)."""
