"""Tests on a real SocketCAN interface (marker `socketcan`): where they run is in conftest.py."""
