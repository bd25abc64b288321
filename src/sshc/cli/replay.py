"""``sshc replay FILE``: re-run a recorded session's controller offline and plot the session.

Exit status 0 when the replayed outputs equal the recorded ones bit for bit, 1 when they differ,
2 for a file that is not a recording.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run a recorded session offline; check the outputs bit for bit; plot it",
        description="Re-run the controller of a recording (sshc run --record) on its recorded inputs, "
        "report whether the outputs match bit for bit, and plot the session to a PNG.",
    )
    p.add_argument("file", type=Path, metavar="FILE", help="a recording")
    p.add_argument("--plot", type=Path, metavar="PNG", help="figure path (default FILE with .png)")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sshc.runtime.recording import read_recording
    from sshc.runtime.replay import plot_session, replay

    try:
        rec = read_recording(args.file)
        result = replay(rec)
    except (ValueError, OSError, KeyError) as exc:
        print(f"sshc replay: {exc}", file=sys.stderr)
        return 2
    state = "clean close" if rec.end is not None else "no end line (the session did not close cleanly)"
    print(f"{args.file}: {result.ticks} ticks, {state}")
    if result.identical:
        print("replay: outputs and estimates identical bit for bit")
    else:
        print(
            f"replay: DIFFERENT from tick {result.first_mismatch}: max |output diff| "
            f"{result.max_output_diff:.3g} rad, max |estimate diff| {result.max_position_diff:.3g}"
        )
    if not args.no_plot and result.ticks:
        png = args.plot if args.plot is not None else args.file.with_suffix(".png")
        plot_session(rec, png)
        print(f"wrote {png}")
    return 0 if result.identical else 1
