"""Robot descriptions bundled with wbqp (URDF files and the builders that write them)."""
