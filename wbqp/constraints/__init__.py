"""wbqp.constraints."""
