"""wbqp.tasks."""
