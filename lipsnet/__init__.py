"""LipsNet: Lipschitz-bounded actor networks (placeholder, see issue 4)."""
