"""datalog."""
