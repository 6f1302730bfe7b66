"""The shipped feed profiles' names (no imports: the command line's help lists them at once)."""

SHIPPED = ("bosch-mm7", "j1939", "xsens-mti", "xsens-mti-rates")
NATIVE = "native"  # sdins.dbc's own pulse-count frames (the default; not a profile file)
