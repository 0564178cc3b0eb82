"""prru_pin."""
