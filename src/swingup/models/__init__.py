"""Symbolic plant models: :class:`System`, the cart-pendulum family and its presets, plant families,
the speed-loop augmentation."""

from .actuator import SPEED_STATE, with_speed_loop
from .families import FAMILIES, Encoder, Family, get_family, register_family
from .families.cart_pendulum import Link, cart_pendulum, is_cart_pendulum, links_from_params
from .families.presets import double_pendulum, paper_pendulum, triple_pendulum
from .system import InputInfo, StateInfo, System

__all__ = [
    # a model
    "System",
    "StateInfo",
    "InputInfo",
    # the cart-pendulum family and its presets
    "Link",
    "cart_pendulum",
    "links_from_params",
    "is_cart_pendulum",
    "paper_pendulum",
    "double_pendulum",
    "triple_pendulum",
    # plant families (the encoders of the apparatus, parameters as JSON)
    "Family",
    "Encoder",
    "FAMILIES",
    "register_family",
    "get_family",
    # the speed loop in the model (actuator-aware designs)
    "with_speed_loop",
    "SPEED_STATE",
]
