"""liveteach."""
