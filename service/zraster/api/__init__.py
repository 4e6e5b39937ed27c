"""The HTTP service's parts: settings, errors, dependencies, and one router per group of routes."""
