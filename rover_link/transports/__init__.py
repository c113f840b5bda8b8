"""Rover-link transports: one interface (``base.Transport``), chosen by ``[link] transport``.

The backends (CAN, UDP radio, serial radio) are imported only when
``transport_class(name)`` asks for one.
"""

from rover_link.transports.base import TRANSPORTS, Frame, Transport, TransportError, transport_class

__all__ = ["TRANSPORTS", "Frame", "Transport", "TransportError", "transport_class"]
