"""`qr3d profiles [list]` / `qr3d profiles show NAME [--set ...]`."""

from __future__ import annotations

import argparse
import sys

from ..profile import list_profiles, load_profile
from .common import add_set_argument


def arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="profiles_action", metavar="ACTION")
    sub.add_parser("list", help="list the bundled profiles (the default)")
    show = sub.add_parser("show", help="print a profile with --set applied, as TOML")
    show.add_argument("name", help="a bundled profile name or a path to a .toml file")
    add_set_argument(show)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "profiles_action", None) == "show":
        prof = load_profile(args.name, base_dir=None, sets=args.sets)
        print(f"# {prof.name} from {prof.origin}" + (f", with {len(args.sets)} --set" if args.sets else ""))
        sys.stdout.write(prof.to_toml())
        return 0
    for name in list_profiles():
        desc = load_profile(name).description
        print(f"{name}\t{desc}")
    return 0
