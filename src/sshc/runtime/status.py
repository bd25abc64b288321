"""The runtime's live status line and its end-of-session summary, as text."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sshc.runtime.loop import Runtime

__all__ = ["format_summary", "status_line"]


def status_line(rt: Runtime, *, newest: int | None = None) -> str:
    """``rate | latency p99 | overruns | dropped | watchdog`` of the session so far; the latency
    p99 over the ``newest`` ticks (None: every tick kept; the loop's live line: the ticks since
    the line before)."""
    s = rt.stats.live(rt.period, newest)
    dropped = rt.source.counts.n_dropped + rt.link.counts.n_dropped
    state = (
        "HOLD"
        if rt.last_tick is not None and rt.last_tick.hold
        else ("ACTIVE" if rt.watchdog_active else "ok")
    )
    live = rt.nis.live if rt.nis is not None else getattr(rt.controller, "live", None)
    nis = f" | {live.status}" if live is not None else ""
    return (
        f"{s.rate_hz:7.1f} Hz | latency p99 {s.latency_p99 * 1e3:6.3f} ms | overruns {s.overruns}"
        f" | dropped {dropped} | stale cmd {rt.source.counts.stale_ticks} fb {rt.link.counts.stale_ticks}"
        f" | watchdog {state}{nis}"
    )


def format_summary(summary: dict[str, Any]) -> str:
    """The end-of-session summary as a few lines of text."""
    t = summary["timing"]
    lines = [
        f"ticks {int(t['ticks'])} at {t['rate_hz']:.1f} Hz; latency p50 {t['latency_p50'] * 1e3:.3f}"
        f" p99 {t['latency_p99'] * 1e3:.3f} max {t['latency_max'] * 1e3:.3f} ms; jitter p99"
        f" {t['jitter_p99'] * 1e3:.3f} max {t['jitter_max'] * 1e3:.3f} ms; overruns {int(t['overruns'])},"
        f" missed ticks {int(t['missed'])}",
        "source: " + ", ".join(f"{k} {v}" for k, v in summary["source"].items()),
        "link:   " + ", ".join(f"{k} {v}" for k, v in summary["link"].items()),
        "controller: " + ", ".join(f"{k} {int(v)}" for k, v in summary["controller"].items()),
        f"watchdog trips {summary['watchdog_trips']}; errors {summary['errors'] or 'none'}",
    ]
    nis = summary.get("nis")
    if nis is not None:
        blocks = []
        for name in ("feedback", "commands"):
            b = nis[name]
            blocks.append(
                f"{name} {b['fraction_outside']:.3f} of {b['windows']} windows outside"
                f" ({b['above']} above, {b['below']} below)"
            )
        lines.append(
            f"NIS ({nis['window']}-tick windows, {100 * (1 - nis['alpha']):g} % bounds): " + "; ".join(blocks)
        )
    return "\n".join(lines)
