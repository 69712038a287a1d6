"""flightval: optimal commands for aircraft with saturating actuators, validated in JSBSim."""

__version__ = "0.1.0"
