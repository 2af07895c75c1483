"""relaxfinger: muscle forces of the middle finger by certified convex optimisation."""

__version__ = "0.1.0"
