"""A large fleet in the supervisor: the cycle rate it achieves at the default speed, beside the 2-drone scenario.

    .venv/bin/python benchmarks/fleet_supervisor.py [--scenario reach2d-fleet-16] [--seconds 20] [--browser]

The real server (``webui.app.App`` over a ``hybridnav.session.Session`` at the speed a new session
plays at, as ``hybridnav serve`` starts it) plays the mission in this process for ``--seconds``;
the cycles the session advanced and the scene redraws the app sent are counted per second of wall
time, with the server's CPU use. The 2-drone ``reach2d-obstacles`` is measured the same way in
the same run as the baseline. With ``--browser`` a page of Debian's chromium (software WebGL,
driven by Playwright as in benchmarks/ui_rates.py) is connected while it plays and the rendered
scene updates are counted in the page too.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from hybridnav.session import Session  # noqa: E402
from webui.app import App  # noqa: E402

BASELINE = "reach2d-obstacles"


def measure(scenario: str, seed: int, seconds: float, browser, state_dir: Path,  # type: ignore[no-untyped-def]
            dpr: float | None = None) -> dict:
    session = Session(scenario, seed)          # the default speed, as `hybridnav serve` plays
    app = App(session, port=0, state_dir=state_dir)
    try:
        out = {"scenario": scenario, "drones": session.config.n_drones, "speed": session.speed,
               "targets": session.config.n_targets, "obstacles": session.config.n_obstacles,
               "world": "x".join(str(v) for v in session.config.shape)}
        if browser is not None:
            from ui_rates import measure_rate, open_ready

            url = app.url + (f"/?fixedDpr={dpr:g}" if dpr else "")
            page, _, _ = open_ready(browser, url, {"width": 1280, "height": 800})
            r = measure_rate(page, session, app, seconds)
            out.update(window_s=r["seconds"], cycles_s=r["cycles_s"], redraws_s=r["redraws_s"], cpu_pct=r["cpu_pct"],
                       page_updates_hz=r["updates_hz"], page_fps=r["fps"])
            page.close()
        else:
            session.play()
            time.sleep(1.0)   # past the first cycles (plans, kernels)
            c0, r0, w0, cpu0 = session.cycle, app.redraws, time.perf_counter(), time.process_time()
            # The window ends early when the mission is over (the session pauses itself then).
            while session.playing and time.perf_counter() - w0 < seconds:
                time.sleep(0.05)
            c1, r1, w1, cpu1 = session.cycle, app.redraws, time.perf_counter(), time.process_time()
            session.pause()
            out["window_s"] = w1 - w0
            out.update(cycles_s=(c1 - c0) / (w1 - w0), redraws_s=(r1 - r0) / (w1 - w0),
                       cpu_pct=100 * (cpu1 - cpu0) / (w1 - w0))
        return out
    finally:
        app.close()
        session.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="reach2d-fleet-16")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--browser", action="store_true", help="connect a chromium page while playing")
    p.add_argument("--dpr", type=float, default=None,
                   help="with --browser: open the page with viser's ?fixedDpr=DPR (README: a browser without GPU)")
    args = p.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.1f} at start")
    state_dir = Path("/tmp") / f"fleet-supervisor-{os.getpid()}"
    rows = []
    if args.browser:
        from playwright.sync_api import sync_playwright
        from ui_rates import CHROMIUM, CHROMIUM_ARGS

        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for name in (BASELINE, args.scenario):
                rows.append(measure(name, args.seed, args.seconds, browser, state_dir, args.dpr))
            browser.close()
    else:
        for name in (BASELINE, args.scenario):
            rows.append(measure(name, args.seed, args.seconds, None, state_dir))
    base = rows[0]
    print(f"{'scenario':<22}{'drones':>7}{'targets':>8}{'obst.':>6}{'world':>9}{'speed':>7}"
          f"{'cycles/s':>10}{'of speed':>9}{'redraws/s':>10}{'CPU %':>7}{'window s':>9}"
          + ("{:>12}".format("page upd/s") if args.browser else ""))
    for r in rows:
        line = (f"{r['scenario']:<22}{r['drones']:>7}{r['targets']:>8}{r['obstacles']:>6}{r['world']:>9}"
                f"{r['speed']:>7g}{r['cycles_s']:>10.2f}{100 * r['cycles_s'] / r['speed']:>8.0f}%"
                f"{r['redraws_s']:>10.2f}{r['cpu_pct']:>7.0f}{r.get('window_s', r.get('seconds', 0.0)):>9.1f}")
        if args.browser:
            line += f"{r['page_updates_hz']:>12.2f}"
        print(line)
    print(f"cycles/s of {rows[1]['scenario']} against {BASELINE}: {rows[1]['cycles_s'] / base['cycles_s']:.2f}x")


if __name__ == "__main__":
    main()
