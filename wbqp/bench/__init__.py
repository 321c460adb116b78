"""wbqp.bench."""
