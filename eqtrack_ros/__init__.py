"""eqtrack_ros: symmetry-reduced RL trajectory-tracking controllers for free-flying robots."""

__version__ = "0.1.0"
