"""Readers and writers: each format versioned, each validating at the edge."""
