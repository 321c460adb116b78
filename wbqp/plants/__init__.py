"""wbqp.plants."""
