"""Peer tools a user might pick instead, wrapped behind the same solver interface."""
