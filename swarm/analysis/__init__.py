"""What is computed from a run's record: the metrics and summary.json."""
