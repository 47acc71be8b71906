"""``skydock keys``: the signing key of the carrier-child link.

::

    skydock keys new --out FILE [--force]   a new 32-byte key for one vehicle pair (mode 0600, atomic)
    skydock keys check FILE                 read a key file as the companion would; print its fingerprint

Copy the same file to both companions (``docs/deploy_link.md``); compare the fingerprints
``check`` prints on each vehicle to know they hold the same key without showing it.
"""

from __future__ import annotations

import argparse
from typing import Any


def _new(args: argparse.Namespace) -> int:
    from skydock.deploy.keys import fingerprint, write_key

    key = write_key(args.out, force=args.force)
    print(f"wrote {args.out} (mode 0600, fingerprint {fingerprint(key)}); copy it to both companions of the pair")
    return 0


def _check(args: argparse.Namespace) -> int:
    from skydock.deploy.keys import fingerprint, load_key

    key = load_key(args.file)
    print(f"{args.file}: skydock MAVLink signing key, fingerprint {fingerprint(key)}")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``keys`` group (``new``, ``check``)."""
    keys = subparsers.add_parser("keys", help="the signing key of the carrier-child MAVLink link")
    sub = keys.add_subparsers(dest="keys_command", metavar="SUBCOMMAND")

    def _help(_: argparse.Namespace) -> int:
        keys.print_help()
        return 2

    keys.set_defaults(func=_help)
    n = sub.add_parser(
        "new",
        help="write a new 32-byte signing key for one vehicle pair",
        description="Write a new 32-byte MAVLink 2 signing key (secrets.token_bytes) as a 'skydock-mavlink-key 1' "
        "text file, mode 0600, atomically. Copy the file to both companions of the pair.",
    )
    n.add_argument("--out", metavar="FILE", required=True, help="the key file to write")
    n.add_argument("--force", action="store_true", help="replace an existing key file")
    n.set_defaults(func=_new)
    c = sub.add_parser(
        "check",
        help="read a key file and print its fingerprint",
        description="Read a key file as the companion does (format, length, mode 0600) and print its fingerprint.",
    )
    c.add_argument("file", metavar="FILE", help="the key file")
    c.set_defaults(func=_check)
