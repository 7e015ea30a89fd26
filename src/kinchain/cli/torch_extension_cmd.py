"""``kinchain torch-extension``: build kinchain's optional native autograd node for torch, or
say where it is and whether it loads (`kinchain.kinematics.torch_extension`)."""

from __future__ import annotations

import argparse
from typing import Any

HELP = "build (or locate) the optional torch extension: FK + backward at small batches as a native node"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "torch-extension",
        help=HELP,
        description=(
            "Compile kinchain's native autograd node against the torch installed here (a C++ compiler "
            "and torch's headers needed; ~20-60 s, once per torch version), or report where it is. "
            "kinchain uses it by itself once built; the numbers are the same without it."
        ),
    )
    p.add_argument("action", choices=("build", "status"), help="build: compile it (unless built); status: report")
    p.add_argument("--force", action="store_true", help="build again even if it is built")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.kinematics import torch_extension

    if args.action == "build":
        path = torch_extension.build(force=args.force)
        print(f"built: {path}")
        return 0
    torch_extension.library_path()  # without torch: its one-line error, before _torch imports torch
    import kinchain.kinematics._torch  # noqa: F401  (loads the library where it can, as a first tensor call does)

    info = torch_extension.status()
    for key in ("path", "built", "loaded", "disabled"):
        print(f"{key}: {info[key]}")
    return 0
