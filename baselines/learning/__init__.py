"""Learning: ``puma-train``, model directories and their loading, and policies from outside the package."""
