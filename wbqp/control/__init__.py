"""wbqp.control."""
