"""Operator models: input sources that stand in for a person."""
