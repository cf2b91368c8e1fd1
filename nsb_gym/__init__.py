"""nsb_gym."""
