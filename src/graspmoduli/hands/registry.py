"""The hands this package can build, by name: ``load_hand("sdh")``."""

from __future__ import annotations

from collections.abc import Callable

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.hand import Hand
from graspmoduli.hands.sdh import load_sdh

__all__ = ["DEFAULT_HAND", "HANDS", "load_hand", "load_touch_sensor"]

#: hand name -> builder (each built once per process)
HANDS: dict[str, Callable[[], Hand]] = {"sdh": load_sdh}
#: the hand used when none is named
DEFAULT_HAND = "sdh"


def load_hand(hand: str | Hand | None = None) -> Hand:
    """The hand called ``hand`` (default :data:`DEFAULT_HAND`); a :class:`Hand` is returned as it is.

    Raises:
        InvalidArgumentError: an unknown name (the message lists the available ones).
    """
    if isinstance(hand, Hand):
        return hand
    name = DEFAULT_HAND if hand is None else hand
    if name not in HANDS:
        raise InvalidArgumentError(f"unknown hand {name!r}; available: {', '.join(sorted(HANDS))}")
    return HANDS[name]()


def load_touch_sensor(hand: str | Hand):
    """The touch sensor that closes ``hand``'s fingers (:class:`~graspmoduli.hands.touch.SDHTouch` for the SDH).

    Raises:
        InvalidArgumentError: a hand without a touch sensor.
    """
    from graspmoduli.hands.touch import SDHTouch

    h = load_hand(hand)
    if h.name != "sdh":
        raise InvalidArgumentError(f"no touch sensor for hand {h.name!r}; available: sdh")
    return SDHTouch(hand=h)
