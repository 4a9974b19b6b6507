"""Child-process entry points of ``python -m bench link`` (one OS process per link side)."""
