"""attacks: filled by the end-to-end slice (issue 3)."""
