#!/usr/bin/env python
"""Build-and-run helper for the hand-written C99 ILC baseline (benchmarks/c_loop/ilc_rk4.c).

The C source is compiled with ``gcc -O2 -std=c99 ... -lm`` into a cache
directory keyed by a hash of the source and the compiler command, so repeated
runs do not recompile and concurrent runs cannot see a half-written binary
(the binary is written to a temporary name and renamed into place).

The cache directory is ``$RCOPT_BENCH_CACHE`` if set, else
``<tempdir>/rcopt_bench_c_loop``.  The compiler is ``$CC`` if set, else
``gcc`` found on PATH (or ``/usr/bin/gcc``).

Timing is done inside the C program (clock_gettime(CLOCK_MONOTONIC) around
all trials); the C program prints the JSON line itself and this helper
re-emits it (parsed) from ``main``.

Usage::

    python benchmarks/ilc_c_loop.py --trials 80
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "c_loop" / "ilc_rk4.c"
CFLAGS = ["-O2", "-std=c99"]
LDLIBS = ["-lm"]
DEFAULT_TRIALS = 80


class CompilerNotFound(RuntimeError):
    """No C compiler available."""


def find_compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or (cc if os.path.isfile(cc) else None)
    found = shutil.which("gcc")
    if found:
        return found
    return "/usr/bin/gcc" if os.path.isfile("/usr/bin/gcc") else None


def cache_dir() -> Path:
    d = os.environ.get("RCOPT_BENCH_CACHE")
    return Path(d) if d else Path(tempfile.gettempdir()) / "rcopt_bench_c_loop"


def build(force: bool = False) -> Path:
    """Compile the C baseline (if needed) and return the path of the executable."""
    cc = find_compiler()
    if cc is None:
        raise CompilerNotFound("no C compiler found (set $CC or install gcc)")
    src = SOURCE.read_bytes()
    cmd_key = " ".join([cc, *CFLAGS, *LDLIBS]).encode()
    digest = hashlib.sha256(src + b"\0" + cmd_key).hexdigest()[:16]
    out_dir = cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    exe = out_dir / f"ilc_rk4_{digest}"
    if exe.exists() and not force:
        return exe
    fd, tmp = tempfile.mkstemp(prefix=exe.name + ".", suffix=".tmp", dir=out_dir)
    os.close(fd)
    try:
        proc = subprocess.run(
            [cc, *CFLAGS, "-o", tmp, str(SOURCE), *LDLIBS],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"C compilation failed ({proc.returncode}):\n{proc.stderr}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, exe)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return exe


def run(n_trials: int = DEFAULT_TRIALS) -> dict:
    """Build (cached) and run the C baseline; return its parsed JSON dict."""
    n_trials = int(n_trials)
    if n_trials < 1:
        raise ValueError("n_trials must be >= 1")
    exe = build()
    proc = subprocess.run([str(exe), str(n_trials)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"C baseline failed ({proc.returncode}):\n{proc.stderr}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if len(lines) != 1:
        raise RuntimeError(f"expected one JSON line from the C baseline, got:\n{proc.stdout}")
    return json.loads(lines[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=DEFAULT_TRIALS)
    ap.add_argument("--rebuild", action="store_true", help="force recompilation")
    args = ap.parse_args(argv)
    if args.rebuild:
        build(force=True)
    print(json.dumps(run(args.trials)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
