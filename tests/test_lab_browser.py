"""The lab dashboard in a real browser: Playwright driving the system Chromium (`make install` installs
Debian's ``chromium`` when it is missing; Playwright's own browser download cannot run here).

A simulated session (the small request of test_lab, coarse model, x1000 real time) is started from
the page, paused and resumed there, and runs to convergence while the plots update; the errors the
page shows at the end are the server's, and its phases table shows each phase's drive (frequency,
amplitude, duty) as logged. Every axis has a title with its units, no request of the page fails, the near-the-targets plot zooms onto the tolerance, and at 900 px the plots keep most of their
panels (the legends sit above them, not beside).
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from dataclasses import replace
from pathlib import Path

import httpx
import numpy as np
import pytest
import uvicorn
from test_lab import EX, REQUEST, SIM, _free_port, coarse_problem, setup  # noqa: F401 - setup is a fixture

from paddlebot.control.closedloop.plant import read_phase_table
from paddlebot.lab.serve import build_lab

CHROMIUM = os.environ.get("PADDLEBOT_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(not CHROMIUM, reason="no Chromium on PATH (chromium, chromium-browser): `make test` "
                                "installs Debian's as root or with sudo; else set PADDLEBOT_CHROMIUM=/path/to/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]


@pytest.fixture
def server(setup, tmp_path):  # noqa: F811 - the fixture imported above
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", simulate=replace(SIM, speedup=1000.0), problem=pb, autostart=False)
    yield from serve_lab(lab)


def serve_lab(lab):
    """Serve a lab on a free port of 127.0.0.1 and start it; yields (lab, its URL)."""
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(lab.app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    lab.start()
    deadline = time.monotonic() + 20
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    yield lab, f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(10)
    lab.session.close()


def test_the_dashboard_starts_pauses_resumes_and_shows_the_servers_errors(server):
    from playwright.sync_api import expect, sync_playwright

    lab, url = server
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        failed: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
        page.on("requestfailed", lambda r: failed.append(f"failed {r.url}"))
        page.goto(url + "/")
        status = page.locator("#status")
        expect(status).to_have_text("waiting", timeout=20_000)
        expect(page.locator("#summary tr", has_text="plan left")).to_contain_text("no plan yet")
        page.click("#start")
        expect(status).to_have_text("running", timeout=10_000)
        page.wait_for_function("Number(document.body.dataset.updates || 0) >= 2", timeout=20_000)
        page.click("#pause")
        expect(status).to_have_text("paused", timeout=10_000)
        time.sleep(1.5)  # the phase in play plays out; no new one is commanded
        n = httpx.get(url + "/state").json()["phases_commanded"]
        time.sleep(1.0)
        st = httpx.get(url + "/state").json()
        assert st["status"] == "paused" and st["phases_commanded"] == n
        assert httpx.get(url + "/command").json()["command"] == "hold"
        drawn = int(page.evaluate("document.body.dataset.updates"))
        page.click("#resume")
        expect(status).to_have_text("converged", timeout=90_000)
        page.wait_for_function("document.body.dataset.drawnStatus === 'converged'", timeout=20_000)
        assert int(page.evaluate("document.body.dataset.updates")) > drawn + 1  # the plots kept updating
        st = httpx.get(url + "/state").json()
        assert st["status"] == "converged" and st["phases_commanded"] > n
        for robot, err in st["errors_m"].items():
            shown = page.locator(f'#robots tr[data-robot="{robot}"] td.err').inner_text()
            assert shown == f"{err * 1e6:.4g}" or float(shown) == pytest.approx(err * 1e6, rel=1e-3), (robot, shown, err)
            assert err <= st["tolerance_m"]
        for plot in ("xy", "xz", "errors", "maps"):
            assert page.locator(f"#{plot} .main-svg").count() >= 1
        _axis_titles_have_units(page)
        _near_the_targets_zooms_onto_the_tolerance(page, st)
        _phases_show_their_drive(page, read_phase_table(lab.session.dir / "phase_table.csv"))
        assert page.locator("#slice-pick").is_hidden()  # one drive slice: nothing to pick
        page.screenshot(path=str(lab.session.dir / "dashboard.png"), full_page=True)
        page.set_viewport_size({"width": 900, "height": 900})
        _plots_keep_most_of_their_panels(page)
        page.screenshot(path=str(lab.session.dir / "dashboard_900px.png"), full_page=True)
        assert errors == []
        assert failed == []
        # the icon is in the page, so a browser asks for no /favicon.ico (headless Chromium never asks)
        icon = page.evaluate("""async () => { const href = document.querySelector('link[rel="icon"]').href;
            const img = new Image(); img.src = href; await img.decode(); return [href.slice(0, 19), img.naturalWidth]; }""")
        assert icon[0] == "data:image/svg+xml," and icon[1] > 0, icon
        browser.close()


SURFACE = (  # two robots of the small request on a drive grid: 2 amplitudes x 2 duties x 4 frequencies
    REQUEST.split("[[robots]]\nname = \"C\"")[0]
    + '[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
      'amplitudes_T = [7e-3, 14e-3]\nduties = [0.3, 0.5]\n[planner.frequencies_Hz]\nmin = 0.5\nmax = 20.0\ncount = 4\n'
)


@pytest.fixture
def surface_server(tmp_path):
    req = tmp_path / "surface.toml"
    req.write_text(SURFACE)
    pb = coarse_problem(req, tmp_path / "cache")
    lab = build_lab(req, tmp_path / "log", simulate=replace(SIM, speedup=1000.0), problem=pb)
    yield from serve_lab(lab)


def test_the_dashboard_shows_a_surface_sessions_drive_slice_by_slice(surface_server):
    """A request over amplitudes and duties: the selector lists the grid's slices, each pick redraws the
    speed maps with that slice's nominal, learned and measured speeds (read back from the plot), and the
    phases table gives each phase's amplitude in mT and duty in %."""
    from playwright.sync_api import expect, sync_playwright

    lab, url = surface_server
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        assert lab.session.wait(90), lab.session.state()
        st = httpx.get(url + "/state").json()
        page.wait_for_function(f"document.body.dataset.drawnStatus === {st['status']!r}", timeout=20_000)
        expect(page.locator("#status")).to_have_text(st["status"])
        maps = httpx.get(url + "/dashboard").json()["maps"]
        slices = maps["slices"]
        assert sorted((round(s["amplitude_T"] * 1e3, 9), round(s["duty"] * 100, 9)) for s in slices) == [
            (7, 30), (7, 50), (14, 30), (14, 50)], slices
        expect(page.locator("#slice-pick")).to_be_visible()
        options = page.eval_on_selector_all("#slice option", "os => os.map(o => [o.value, o.textContent])")
        assert [v for v, _ in options] == ["play"] + [str(k) for k in range(len(slices))], options
        for (_, text), s in zip(options[1:], slices):
            assert text.startswith(s["label"]), (text, s)
        assert len({tuple(maps["nominal_m_s"][0][k]) for k in range(len(slices))}) == len(slices)  # tell-apart
        shown = int(page.evaluate("document.getElementById('maps').dataset.slice"))  # the slice last in play
        for k in [k for k in range(len(slices)) if k != shown] + [shown]:  # each pick another slice
            page.select_option("#slice", str(k))
            page.wait_for_function(f"document.getElementById('maps').dataset.slice === '{k}'", timeout=5_000)
            _the_plot_shows_the_slice(page, lab.session.robots, maps, k)
            assert slices[k]["label"] in page.locator("#maps-title").inner_text()
        logged = read_phase_table(lab.session.dir / "phase_table.csv")
        _phases_show_their_drive(page, logged)
        grid = {(s["amplitude_T"], s["duty"]) for s in slices}
        assert {(p.amplitude_T, p.duty) for p in logged} <= grid, logged
        assert errors == []
        page.screenshot(path=str(lab.session.dir / "dashboard_surface.png"), full_page=True)
        browser.close()


def _the_plot_shows_the_slice(page, robots: list[str], maps: dict, k: int) -> None:
    """Each robot's nominal and learned speeds (um/s) on the grid, and its measured points, are slice k's."""
    data = page.evaluate("""() => Object.fromEntries(document.getElementById("maps").data
        .filter(t => t.x.length && t.x[0] !== null).map(t => [t.name, [t.x, t.y]]))""")
    um = lambda v: [None if u is None else u * 1e6 for u in v]  # noqa: E731
    for i, r in enumerate(robots):
        assert data[f"{r} nominal"][0] == maps["frequency_Hz"], r
        _same(data[f"{r} nominal"][1], um(maps["nominal_m_s"][i][k]), f"{r} nominal")
        _same(data[f"{r} learned"][1], um(maps["learned"][i]["mean"][k]), f"{r} learned")
        ms = [o for o in maps["measured"][i] if o[3] == k]
        got = data.get(f"{r} measured (±2 sd)", [[], []])
        _same(got[0], [o[0] for o in ms], f"{r} measured f")
        _same(got[1], um([o[1] for o in ms]), f"{r} measured U")


def _same(shown: list, served: list, what: str) -> None:
    """The plot's numbers are the server's (to the last bits a scaling by 1e6 may change); None where None."""
    assert len(shown) == len(served) and all((a is None) == (b is None) for a, b in zip(shown, served)), (what, shown, served)
    assert [a for a in shown if a is not None] == pytest.approx([b for b in served if b is not None], rel=1e-12), what


PLOTS = ("xy", "xz", "near", "errors", "maps")


def _axis_titles_have_units(page) -> None:
    """Every axis title is drawn (the plotly.js the page uses draws only ``{text: ...}`` titles) with its unit;
    every plot has a title."""
    titles = page.evaluate("""ids => Object.fromEntries(ids.map(id => [id,
        [...document.querySelectorAll(`#${id} text.xtitle, #${id} text.x2title, #${id} text.ytitle, #${id} text.y2title`)]
        .map(e => e.textContent)]))""", list(PLOTS))
    assert titles == {
        "xy": ["x (mm)", "y (mm)"], "xz": ["x (mm)", "z (mm)"],
        "near": ["Δx (µm)", "Δx (µm)", "Δy (µm)", "Δz (µm)"],
        "errors": ["drive clock (h)", "distance from target (µm)"], "maps": ["frequency (Hz)", "mean speed (µm/s)"],
    }, titles
    for plot in PLOTS:  # the plot titles are their panels' headings
        assert page.locator(f".panel:has(#{plot}) h2").inner_text().strip(), plot


def _near_the_targets_zooms_onto_the_tolerance(page, st: dict) -> None:
    """Converged, the robots are within a tolerance of their targets: the plot spans 3 tolerances each side,
    the circle is a third of it on screen, and each robot's latest estimate is drawn inside it."""
    tol_um = st["tolerance_m"] * 1e6
    near = page.evaluate("""() => { const gd = document.getElementById("near"), L = gd._fullLayout;
        const circles = [...gd.querySelectorAll(".shapelayer path")].map(p => p.getBoundingClientRect());
        return { ranges: ["xaxis", "yaxis", "xaxis2", "yaxis2"].map(a => L[a].range),
                 lengths: ["xaxis", "yaxis", "xaxis2", "yaxis2"].map(a => L[a]._length),
                 circles: circles.map(b => [b.width, b.height]),
                 now: gd.data.filter(t => t.name.endsWith(" now")).map(t => [t.name, t.x[0], t.y[0]]) }; }""")
    for lo, hi in near["ranges"]:
        assert (lo, hi) == (pytest.approx(-3 * tol_um, rel=1e-9), pytest.approx(3 * tol_um, rel=1e-9)), near["ranges"]
    assert len(near["circles"]) == 2
    for (w, h), length in zip(near["circles"], near["lengths"][::2]):
        assert w == pytest.approx(length / 3, rel=0.05) and h == pytest.approx(w, rel=0.05), (w, h, length)  # round
    assert len(near["now"]) == 2 * len(st["robots"])
    for name, x, y in near["now"]:
        assert np.hypot(x, y) <= tol_um * (1 + 1e-9), (name, x, y)


def _phases_show_their_drive(page, logged: list) -> None:
    """Each row of the phases table is a logged phase (by its index): its axis, frequency, amplitude in mT,
    duty in % and cycles."""
    head = page.locator("#phases thead th").all_inner_texts()
    assert head[:6] == ["#", "axis", "f (Hz)", "B (mT)", "duty (%)", "cycles"], head
    rows = page.eval_on_selector_all("#phases tbody tr", "rs => rs.map(r => [...r.cells].map(c => c.textContent))")
    # the page lists the phases it saw in play, sampled by the state stream (<= 5 updates/s): at x1000 a
    # phase lasts 0.1-1 s, so how many it sees depends on the machine's load (none is possible)
    rows = [r for r in rows if r != ["no phase played yet"]]
    for row in rows:
        ph = logged[int(row[0])]
        assert row[1] == ph.label and int(row[5]) == ph.n_cycles, (row, ph)
        shown = [float(v) for v in row[2:5]]  # 3-4 significant digits
        assert shown == pytest.approx([ph.frequency_Hz, ph.amplitude_T * 1e3, ph.duty * 100], rel=5e-3), (row, ph)


def _plots_keep_most_of_their_panels(page) -> None:
    """At 900 px each plot area is most of its figure's width and larger than its legend."""
    sizes = page.evaluate("""async ids => { await Promise.all(ids.map(id => Plotly.Plots.resize(id)));
        return Object.fromEntries(ids.map(id => { const gd = document.getElementById(id), L = gd._fullLayout;
            const lg = gd.querySelector(".legend").getBoundingClientRect();
            return [id, { W: L.width, H: L.height, w: L._size.w, h: L._size.h, lw: lg.width, lh: lg.height }]; })); }""",
                          list(PLOTS))
    assert sizes["xy"]["W"] < 320, sizes  # three panels side by side in 900 px
    for plot, s in sizes.items():
        assert s["w"] >= 0.7 * s["W"], (plot, s)
        assert s["w"] * s["h"] >= 2 * s["lw"] * s["lh"], (plot, s)


#: ten variants of the paper's robot 1 (magnetized length, disk radius and time constant, cilium length), whose
#: speed maps differ in shape (several change sign); 0.3-0.5 mm moves, beyond the end game's 0.2 mm (whose tight
#: whole-cycle plans of ten robots take the MILP seconds), so that the session starts with the far stage's probes
TEN = [(2.5e-6, 15e-6, 0.02, 60e-6), (2.5e-6, 15e-6, 0.12, 60e-6), (7.5e-6, 25e-6, 0.08, 60e-6),
       (7.5e-6, 25e-6, 0.02, 60e-6), (7.5e-6, 25e-6, 0.3, 60e-6), (2.5e-6, 15e-6, 0.01, 45e-6),
       (10e-6, 30e-6, 0.04, 60e-6), (5e-6, 20e-6, 0.05, 60e-6), (2.5e-6, 15e-6, 0.01, 80e-6), (10e-6, 30e-6, 0.15, 60e-6)]


def ten_robot_request(d) -> Path:
    """A request of ten robots (TEN; names of different lengths) with seeded 0.3-0.5 mm moves, 12 frequencies."""
    base = (EX / "robot1.toml").read_text()
    rng = np.random.default_rng(0)
    moves = rng.normal(size=(len(TEN), 3))
    moves *= rng.uniform(0.3, 0.5, (len(TEN), 1)) / np.linalg.norm(moves, axis=1, keepdims=True)  # mm
    text = ""
    for k, (ml, disk, tau, length) in enumerate(TEN):
        cfg = d / f"ten_{k}.toml"
        cfg.write_text(base.replace("magnetized_length_m = 2.5e-6", f"magnetized_length_m = {ml}")
                       .replace("radius_m = 15e-6", f"radius_m = {disk}").replace("time_constant_s = 0.02", f"time_constant_s = {tau}")
                       .replace("length_m = 60e-6", f"length_m = {length}"))
        start = np.array([0.5 * k, 0.0, 0.0])
        name = f"robot{k + 1}" if k % 3 else f"variant_{k + 1}"
        text += (f'[[robots]]\nname = "{name}"\nconfig = "{cfg.as_posix()}"\nstart_mm = {start.tolist()}\n'
                 f'target_mm = {(start + moves[k]).tolist()}\n')
    path = d / "ten.toml"
    path.write_text(text + '[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
                    '[planner.frequencies_Hz]\nmin = 0.3\nmax = 25.0\ncount = 12\n')
    return path


@pytest.fixture
def ten_server(tmp_path):
    req = ten_robot_request(tmp_path)
    lab = build_lab(req, tmp_path / "log", simulate=replace(SIM, scatter=0.1, speedup=1000.0),
                    problem=coarse_problem(req, tmp_path / "cache"))
    served = serve_lab(lab)
    yield next(served)
    if not lab.session.over:  # the controller's thread would play on (a 10-robot session runs for minutes)
        lab.session.control("abort")
    next(served, None)


@pytest.mark.long  # ten robots' maps and plans: ~130 s in CI on 2 cores (beyond its budget)
def test_the_dashboard_reads_at_ten_robots(ten_server):
    """Ten robots: each has its own colour and symbol, the same in the key above the plots, the robots table
    and every plot; the plots' legends give only the line styles (small at ten robots, 900 px wide too); a
    click on a robot in the key hides it from every plot and a second shows it again; a double click shows
    it alone, a second every robot."""
    from playwright.sync_api import sync_playwright

    lab, url = ten_server
    robots = lab.session.robots
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        page.wait_for_function("Number(document.body.dataset.updates || 0) >= 1", timeout=30_000)
        page.wait_for_function("document.getElementById('xy').data.filter(t => t.name.endsWith(' target')).length === 10",
                               timeout=30_000)
        key = page.eval_on_selector_all("#robot-key button.robot", """bs => bs.map(b => [b.dataset.robot,
            getComputedStyle(b.querySelector('.mark')).color, b.querySelector('.mark').textContent])""")
        assert [k[0] for k in key] == robots and len(robots) == 10
        assert len({k[1] for k in key}) == 10 and len({k[2] for k in key}) == 10, key  # ten colours, ten symbols
        # the table is re-rendered on every update: its marks' declared colour (computed styles of a row
        # just replaced can read empty under load)
        table = page.eval_on_selector_all("#robots tbody tr", """rs => rs.map(r => [r.dataset.robot,
            r.querySelector('.mark').style.color])""")
        assert table == [k[:2] for k in key], table
        fits = page.evaluate("(() => { const k = document.getElementById('robot-key'); return [k.scrollWidth, k.clientWidth, k.offsetHeight]; })()")
        assert fits[0] <= fits[1] and fits[2] < 60, fits  # one or two lines, no overflow
        rgb = dict(page.evaluate("""names => { const d = document.createElement('div'); document.body.appendChild(d);
            const out = names.map(n => { const g = document.getElementById('xy').data.find(t => t.name === n);
                d.style.color = g.line.color; return [n, getComputedStyle(d).color]; }); d.remove(); return out; }""", robots))
        assert rgb == {k[0]: k[1] for k in key}, rgb  # a robot's line is its key's colour
        _robot_traces(page, robots, robots)
        legends = page.evaluate("""ids => Object.fromEntries(ids.map(id => [id,
            [...document.querySelectorAll(`#${id} .legend .traces`)].map(e => e.textContent)]))""", list(PLOTS))
        styles = ["tracked", "estimated", "plan ahead", "target"]
        assert legends == {"xy": styles, "xz": styles, "near": ["tracked", "estimated", "latest estimate", "tolerance"],
                           "errors": ["tolerance"], "maps": ["nominal", "learned", "learned ±2 sd", "measured (±2 sd)"]}, legends
        hide = robots[3]
        for shown in ([r for r in robots if r != hide], robots):
            page.wait_for_timeout(700)  # two clicks on one button within the double-click interval are a dblclick
            page.click(f'#robot-key button[data-robot="{hide}"]')
            page.wait_for_function(f"document.getElementById('errors').data.length === {len(shown) + 1}", timeout=20_000)
            _robot_traces(page, robots, shown)
        for shown in (robots[:1], robots):  # a double click: the robot alone, then every robot again
            page.wait_for_timeout(700)
            page.dblclick(f'#robot-key button[data-robot="{robots[0]}"]')
            page.wait_for_function(f"document.getElementById('errors').data.length === {len(shown) + 1}", timeout=20_000)
            _robot_traces(page, robots, shown)
        page.screenshot(path=str(lab.session.dir / "dashboard_ten.png"), full_page=True)
        page.set_viewport_size({"width": 900, "height": 900})
        _plots_keep_most_of_their_panels(page)
        assert errors == []
        browser.close()


def _robot_traces(page, robots: list[str], shown: list[str]) -> None:
    """Every plot draws the robots ``shown`` and no other of ``robots`` (the estimate in the views, the
    latest estimate in the near plot, the error line, the nominal speed map)."""
    names = page.evaluate("""ids => Object.fromEntries(ids.map(id => [id,
        document.getElementById(id).data.map(t => t.name)]))""", list(PLOTS))
    for plot, own in (("xy", "{}"), ("xz", "{}"), ("near", "{} now"), ("errors", "{}"), ("maps", "{} nominal")):
        mine = {own.format(r) for r in robots}
        drawn = [n for n in names[plot] if n in mine]
        assert sorted(set(drawn)) == sorted(own.format(r) for r in shown), (plot, names[plot])
