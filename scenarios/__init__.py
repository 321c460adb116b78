"""Scenario files bundled with wbqp."""
