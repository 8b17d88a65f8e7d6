"""Reference agents (placeholder, see issue 5)."""
