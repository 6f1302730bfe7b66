"""sdins's exceptions: one small tree, as python-can's ``CanError`` and cantools' ``Error`` families.

::

    SdinsError                   every sdins error; ``exit_status`` is the command line's
    +-- ConfigurationError       input refused before the run starts (also a ValueError): status 2
    +-- LinkError                a link that cannot be opened (also an OSError): status 2 at the start;
    |                            ``--reconnect`` retries it, and only it
    +-- FilterError              the filter failed during the run (a non-finite update): status 5,
    |                            the JSON complete up to it
    +-- InternalError            a bug (the text says where): status 70

The codecs' errors (:class:`DecodeError`, :class:`EncodeError`) stay ``ValueError``: a frame that does
not match the contract is bad input, counted by the receiver, never a crash.
"""


class SdinsError(Exception):
    """Every sdins error; ``exit_status`` is the one the command line ends with."""

    exit_status = 1


class ConfigurationError(SdinsError, ValueError):
    """Input refused before the run starts (an option, a config file, a profile, a key)."""

    exit_status = 2


class LinkError(SdinsError, OSError):
    """A link (a CAN bus, a serial port, a side channel) that cannot be opened: refused at the start
    (status 2), retried by ``--reconnect`` during a run."""

    exit_status = 2


class FilterError(SdinsError, RuntimeError):
    """The filter failed during the run (an update that came out non-finite: the state is kept as it
    was before it): status 5; what was written before it stays."""

    exit_status = 5


class InternalError(SdinsError, RuntimeError):
    """A state the code should never reach (a bug: report it with the text)."""

    exit_status = 70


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
