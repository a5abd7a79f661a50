"""The HTTP service (``bagreg serve``)."""
