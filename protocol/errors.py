"""Exceptions of the protocol layer (both are ``ValueError``: bad input, never a crash)."""


class DecodeError(ValueError):
    """A frame that does not match the contract; the text says what was expected and what came."""


class EncodeError(ValueError):
    """Values that do not fit a message (missing signal, out of range, not finite)."""


class UnknownIdError(DecodeError):
    """A standard-ID data frame whose ID is not in the contract."""


class WrongDlcError(DecodeError):
    """A frame of a known message with the wrong DLC or data length."""


class WrongFrameTypeError(DecodeError):
    """A remote, error, CAN FD or extended-ID frame where a classic data frame belongs."""
