"""`benchmarks/e2e_latency.py`'s figures: its runs pooled per contender, and the table of the
floor and the daemon side by side with their ratios. Imported by that script only.
"""

from __future__ import annotations

import os

import numpy as np


def summary(runs: list[dict[str, object]]) -> dict[str, object]:
    """The runs of one kind pooled: every latency together, CPU over all their windows."""
    latencies = np.concatenate([r["latencies_ms"] for r in runs])  # type: ignore[misc]
    ages = np.concatenate([r["request_age_ms"] for r in runs])  # type: ignore[misc]
    cpu = sum(float(r["cpu_s"]) for r in runs)  # type: ignore[arg-type]
    wall = sum(float(r["window_s"]) for r in runs)  # type: ignore[arg-type]
    window_scans = sum(int(r["window_scans"]) for r in runs)  # type: ignore[call-overload]
    medians = [r["daemon_median_ms"] for r in runs if r["daemon_median_ms"] is not None]
    maxima = [r["daemon_max_ms"] for r in runs if r["daemon_max_ms"] is not None]
    return {
        "runs": len(runs),
        **{key: sum(int(r[key]) for r in runs)  # type: ignore[call-overload]
           for key in ("scans", "skipped", "held_after_emulator_stall", "emulator_late_scans",
                       "keepalives", "unmatched_commands", "live_view_messages",
                       "live_view_bytes")},
        "answered": int(latencies.size),
        "polls_per_scan": float(np.mean([r["polls_per_scan"] for r in runs])),  # type: ignore[arg-type]
        # The floor asks for no telemetry: no ages.
        "request_age_median_ms": float(np.median(ages)) if ages.size else None,
        "request_age_max_ms": float(ages.max()) if ages.size else None,
        "emulator_worst_gap_ms": max(float(r["emulator_worst_gap_ms"]) for r in runs),  # type: ignore[arg-type]
        **percentiles(latencies),
        "mean_ms": float(latencies.mean()),
        "cpu_ms_per_scan": cpu * 1e3 / window_scans, "core_share": cpu / wall,
        "peak_rss_mb": max(float(r["peak_rss_mb"]) for r in runs),  # type: ignore[arg-type]
        "window_s": wall,
        "daemon_median_ms": float(np.median(medians)) if medians else None,
        "daemon_max_ms": max(maxima) if maxima else None,
        "load_avg": float(np.mean([r["load_avg"] for r in runs])),
        "live_view": runs[0]["live_view"],
    }


def percentiles(latencies_ms: np.ndarray) -> dict[str, float]:
    return {"p50_ms": float(np.percentile(latencies_ms, 50)),
            "p99_ms": float(np.percentile(latencies_ms, 99)),
            "p999_ms": float(np.percentile(latencies_ms, 99.9)),
            "max_ms": float(latencies_ms.max())}


def rounded(figures: dict[str, object]) -> dict[str, object]:
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()
            if not isinstance(v, np.ndarray)}


ROWS = (("p50_ms", "median, ms", 3), ("p99_ms", "p99, ms", 3), ("p999_ms", "p99.9, ms", 3),
        ("max_ms", "max, ms", 3), ("cpu_ms_per_scan", "CPU per scan, ms", 3))


def report(runs: list[dict[str, object]], rounds: int, scans: int, model: str,
           warmup_scans: int, together: bool = False) -> dict[str, object]:
    """Print the floor and the daemon side by side; return the JSON line's figures.
    `together`: each round ran them at once (`e2e_latency.py --together`), not in turn."""
    daemon = summary([r for r in runs if r["kind"] == "daemon"])
    peer_runs = [r for r in runs if r["kind"] == "peer"]
    peer = summary(peer_runs) if peer_runs else None
    floor_runs = [r for r in runs if r["kind"] == "floor"]
    floor = summary(floor_runs) if floor_runs else None
    order = "the floor and the daemon at once" if together else "the floor then the daemon"
    print(f"e2e, {model} 1081 steps at 40 Hz through ptys: {rounds} round(s) of "
          f"{order if floor else 'the daemon'}, {scans} scans each after "
          f"{warmup_scans} warm-up; last scan byte -> first command byte, pooled over the rounds")
    ratios: dict[str, float] = {}
    excess: dict[str, object] | None = None
    if floor is not None:
        print(f"  {'':22s} {'floor':>10s} {'daemon':>10s} {'daemon/floor':>13s}")
        for key, name, digits in ROWS:
            f, d = float(floor[key]), float(daemon[key])  # type: ignore[arg-type]
            ratios[key] = d / f
            print(f"  {name:22s} {f:10.{digits}f} {d:10.{digits}f} {d / f:12.2f}x")
        f, d = float(floor["core_share"]), float(daemon["core_share"])  # type: ignore[arg-type]
        ratios["core_share"] = d / f
        print(f"  {'share of one core':22s} {f:10.2%} {d:10.2%} {d / f:12.2f}x")
        for key in ("skipped", "keepalives"):
            print(f"  {key:22s} {floor[key]:10d} {daemon[key]:10d}")
        # Each round's pair ran minutes apart at most: its figures are the least noisy. The
        # time the daemon takes beyond the floor's was measured 2026-12-24 at 0.10 to 0.12 ms
        # whether the floor took 0.075 or 0.34 ms, so it says more of the daemon than a ratio.
        daemon_runs = [r for r in runs if r["kind"] == "daemon"]
        excess = {}
        for key in ("p50_ms", "p99_ms"):
            per_round = [(float(f[key]), float(d[key]))  # type: ignore[arg-type]
                         for f, d in zip(floor_runs, daemon_runs)]
            total = float(daemon[key]) - float(floor[key])  # type: ignore[arg-type]
            ratios[f"{key}_per_round"] = [d / f for f, d in per_round]  # type: ignore[assignment]
            excess[key], excess[f"{key}_per_round"] = total, [d - f for f, d in per_round]
            print(f"  daemon/floor {key[:-3]} per round: "
                  + ", ".join(f"{d / f:.2f}x" for f, d in per_round))
            print(f"  daemon - floor {key[:-3]}, ms: {total:.3f} (per round "
                  + ", ".join(f"{d - f:.3f}" for f, d in per_round) + ")")
        if peer is not None:
            print("  the peer tree's daemon, and its ratio to the floor: " + ", ".join(
                f"{name} {float(peer[key]):.3f} ({float(peer[key]) / float(floor[key]):.2f}x)"  # type: ignore[arg-type]
                for key, name, _ in ROWS)
                + f", {float(peer['core_share']):.2%} of a core")  # type: ignore[arg-type]
        print(f"  goals: median <= 1.5x the floor's: {ratios['p50_ms']:.2f}x; p99 <= 1.2x "
              f"in a quiet run: {ratios['p99_ms']:.2f}x; CPU < 5 % of a core: "
              f"{float(daemon['core_share']):.2%}")  # type: ignore[arg-type]
    else:
        print(f"  daemon: p50 {daemon['p50_ms']:.3f} ms, p99 {daemon['p99_ms']:.3f} ms, "
              f"p99.9 {daemon['p999_ms']:.3f} ms, max {daemon['max_ms']:.3f} ms, "
              f"{daemon['cpu_ms_per_scan']:.3f} ms CPU per scan, "
              f"{float(daemon['core_share']):.2%} of one core")  # type: ignore[arg-type]
    print(f"  daemon: skipped {daemon['skipped']} of {daemon['scans']} scans; "
          f"{daemon['keepalives']} keep-alives, {daemon['unmatched_commands']} unmatched "
          f"commands; peak RSS {daemon['peak_rss_mb']:.1f} MB")
    if daemon["polls_per_scan"]:
        print(f"  the daemon's GET_VALUES: {daemon['polls_per_scan']:.2f} requests a scan; the newest "
              f"was {daemon['request_age_median_ms']:.1f} ms old at a scan's sending (median; "
              f"max {daemon['request_age_max_ms']:.1f} ms)"
              + (f"; the peer's {peer['polls_per_scan']:.2f}, {peer['request_age_median_ms']:.1f} "
                 f"ms (max {peer['request_age_max_ms']:.1f})" if peer else ""))
    print(f"  the emulator (this process) sent {daemon['emulator_late_scans']} scans over 1.5 "
          f"periods late during the daemon's runs (worst gap {daemon['emulator_worst_gap_ms']:.1f} "
          f"ms); {daemon['held_after_emulator_stall']} scans were answered by the supervisor's "
          f"brake after a gap over 75 ms")
    if daemon["daemon_median_ms"] is not None:
        print(f"  the daemon's own status lines (read done -> command written): median of the "
              f"per-second medians {daemon['daemon_median_ms']:.2f} ms, worst max "
              f"{daemon['daemon_max_ms']:.2f} ms")
    print(f"  load average (1 min) at the end of each run: "
          + ", ".join(f"{r['kind']} {r['load_avg']:.2f}" for r in runs)
          + f", on {os.cpu_count()} CPUs")
    if daemon["live_view"]:
        print(f"  live view {daemon['live_view']}: the client received "
              f"{daemon['live_view_messages']} messages, {daemon['live_view_bytes']} bytes")
    return {**rounded(daemon), "floor": rounded(floor) if floor else None,
            "peer": rounded(peer) if peer else None, "ratios": ratios, "excess_ms": excess,
            "rounds": [rounded({k: r[k] for k in ("round", "kind", "p50_ms", "p99_ms", "p999_ms",
                                                   "cpu_ms_per_scan", "core_share", "load_avg")})
                       for r in runs]}
