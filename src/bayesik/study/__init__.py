"""Monte Carlo studies: run estimators on observations, then score against truth."""
