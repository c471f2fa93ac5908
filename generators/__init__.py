"""Dynamic Primitive Dataset generator: articulated assets -> kinematics -> cameras -> renders + GT."""

__version__ = "0.1.0"
