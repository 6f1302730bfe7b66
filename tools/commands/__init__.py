"""The ``sdins`` subcommands, one module each (as cantools' ``subparsers``): ``add_subparser`` defines
the arguments and help, ``run(args)`` imports what the command needs and calls its run loop, which
lives in a module of its own (importable without argparse). Only argparse and light modules are
imported here, so that ``sdins CMD --help`` answers at once."""

COMMANDS = ("demo", "emulate", "filter", "record", "control", "keygen", "verify", "reproduce", "campaign", "bench")
