"""wbqp.model."""
