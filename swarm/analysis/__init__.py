"""What is computed from a run's record: the metrics, summary.json, the Rerun observer."""
