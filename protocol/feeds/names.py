"""The shipped feed profiles' names (no imports: the command line's help lists them at once)."""

SHIPPED = ("bosch-mm7", "j1939", "xsens-mti", "xsens-mti-rates")  # CAN
SERIAL_SHIPPED = ("kvh-1750", "stim300", "stim300-integrated", "xsens-xbus")  # serial datagrams (protocol/serial)
NATIVE = "native"  # sdins.dbc's own pulse-count frames (the default; not a profile file)


def is_link_name(text: object) -> bool:
    """True for a link a profile may name: lowercase letters, digits and '-' (``"can"``, ``"rs-422"``).

    >>> is_link_name("can"), is_link_name("CAN"), is_link_name("can bus")
    (True, False, False)
    """
    return isinstance(text, str) and bool(text) and text.replace("-", "").isalnum() and text == text.lower()
