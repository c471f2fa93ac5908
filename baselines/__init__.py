"""Built-in baselines and adapters for other methods' outputs."""
