"""Time and peak memory of kinchain on large and hostile inputs (issue 16), each command in a
fresh process measured with /usr/bin/time-like rusage: `info` on a 60 000-joint chain and a
20 000-leaf tree (URDF), loading a 20 000-joint TOML description, and the numpy reference FK
of 1e6 configurations against its output size.

    python bench/bench_hardening.py          # prints a Markdown table
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def chain_urdf(n: int) -> str:
    links = "\n".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "\n".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
        '<origin xyz="0.01 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint>'
        for i in range(n)
    )
    return f'<robot name="chain">\n{links}\n{joints}\n</robot>\n'


def star_urdf(n: int) -> str:
    links = '<link name="base"/>\n' + "\n".join(f'<link name="l{i}"/>' for i in range(n))
    joints = "\n".join(
        f'<joint name="j{i}" type="fixed"><parent link="base"/><child link="l{i}"/></joint>' for i in range(n)
    )
    return f'<robot name="star">\n{links}\n{joints}\n</robot>\n'


def long_toml(n: int) -> str:
    parts = ['kind = "poe"', f"M = [[1, 0, 0, {n}], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"]
    parts += [f"[[joints]]\nname = 'j{i}'\naxis = [0, 0, 1]\npoint = [{i}, 0, 0]\nlimits = [-3, 3]" for i in range(n)]
    return "\n".join(parts) + "\n"


def main() -> None:
    py = sys.executable
    rows = []
    with tempfile.TemporaryDirectory() as d:
        files = {
            "chain60k.urdf": chain_urdf(60_000),
            "star20k.urdf": star_urdf(20_000),
            "long20k.toml": long_toml(20_000),
        }
        for name, text in files.items():
            Path(d, name).write_text(text)
        info = [py, "-m", "kinchain", "info"]
        load = f"import kinchain; kinchain.load({d + '/long20k.toml'!r})"
        fk = "import numpy as np, kinchain; kinchain.load('ur5').fk(np.zeros((1_000_000, 6)), backend='numpy')"
        cases = [
            ("`kinchain info` 60 000-joint chain", [*info, f"{d}/chain60k.urdf"], "chain60k.urdf"),
            ("`kinchain info` 20 000-leaf tree", [*info, f"{d}/star20k.urdf"], "star20k.urdf"),
            ("`kinchain.load` 20 000-joint TOML", [py, "-c", load], "long20k.toml"),
            ("numpy FK of 1e6 configurations (output 122 MB)", [py, "-c", fk], None),
        ]
        probe = (
            "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
            "stdout=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
        )
        for what, cmd, name in cases:
            # each case under its own parent, so that RUSAGE_CHILDREN's maximum is its own
            wrapped = [py, "-c", probe, *cmd]
            t = time.perf_counter()
            out = subprocess.run(wrapped, check=True, capture_output=True, text=True).stdout
            wall = time.perf_counter() - t
            size = f"{os.path.getsize(Path(d, name)) / 1e6:.1f} MB" if name else "-"
            rows.append((what, size, wall, int(out.strip()) / 1024))
    print(f"Load average: {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)\n")
    print("| case | file | wall time | peak RSS |\n|---|---:|---:|---:|")
    for what, size, wall, peak in rows:
        print(f"| {what} | {size} | {wall:.1f} s | {peak:.0f} MB |")


if __name__ == "__main__":
    main()
