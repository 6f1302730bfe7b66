"""``sdins keygen FILE``: a new AES-128 key for authenticated control or outputs
(:func:`sdins.protocol.secoc.write_key`), created readable by its owner alone; an existing file is
never overwritten. Prints the key's check value (the same on every host that holds it).
"""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from sdins.protocol.secoc_keys import key_check_value, write_key

    key = write_key(args.file)
    print(f"wrote a new AES-128 key to {args.file} (mode 0600), check value {key_check_value(key)}")
    return 0


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("keygen", help="make a key for authenticated control and outputs (docs/security.md)")
    p.add_argument("file", help="the key file to create (refused if it exists)")
    p.set_defaults(func=run)
