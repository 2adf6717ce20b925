"""Symbolic plant models."""

from .families.cart_pendulum import Link, cart_pendulum, link_positions, links_from_params
from .families.presets import double_pendulum, paper_pendulum, triple_pendulum
from .system import STATE_KINDS, InputInfo, StateInfo, System

__all__ = [
    "System",
    "StateInfo",
    "InputInfo",
    "STATE_KINDS",
    "Link",
    "cart_pendulum",
    "link_positions",
    "links_from_params",
    "paper_pendulum",
    "double_pendulum",
    "triple_pendulum",
]
