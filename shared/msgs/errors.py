"""Errors raised by the message codec (one root: :class:`MessageError`)."""

from __future__ import annotations

from shared.errors import TamError


class MessageError(TamError):
    """Root of every error raised by :mod:`shared.msgs`."""


class MessageDecodeError(MessageError):
    """CDR bytes that do not decode as the requested type (truncated, garbled, wrong type)."""


class MessageEncodeError(MessageError):
    """A message whose field values cannot be encoded (wrong array length, int out of range)."""


class UnknownMessageTypeError(MessageError):
    """A type name that is not in :data:`shared.msgs.MESSAGE_TYPES`."""
