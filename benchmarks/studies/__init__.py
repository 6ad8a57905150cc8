"""What learns best: the report's studies and the project's own, as compiled programs."""
