"""A real browser over what people look at: the report HTML and ``dagster dev``'s asset graph.

Headless Chromium from Debian's packages (``/usr/bin/chromium``, installed by
``scripts/bootstrap.sh``), driven by Playwright pointed at that executable (Playwright never
downloads a browser here). Skipped when either is missing. Screenshots go to the test's
temporary folder.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = Path(os.environ.get("SYNTHSTAB_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]
REPO = Path(__file__).resolve().parents[2]
GROUPS = {"real", "synthetic", "learning", "evaluation", "reports"}

pytestmark = pytest.mark.slow


@pytest.fixture
def browser_context(tmp_path):
    """A fresh Chromium (own ``--user-data-dir``) as a Playwright persistent context."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (scripts/bootstrap.sh)")
    if not CHROMIUM.is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (scripts/bootstrap.sh installs Debian's)")
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    with sync_api.sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": 1280, "height": 900})
        try:
            yield context
        finally:
            context.close()


def _report_inputs(tmp_path: Path) -> dict[str, str]:
    """A report's inputs: handmade metric rows (strict JSON), a stabilized clip with its
    transforms (for the plots) and an affine-accuracy result."""
    from pipeline.core.atomic import atomic_write_json
    from pipeline.core.layout import Layout
    from pipeline.evaluation import affine_benchmark
    from pipeline.reporting import reports
    from tests.reporting.test_reports import ROWS, _stabilized_clip

    storage = tmp_path / "data"
    layout = Layout(storage)
    atomic_write_json(layout.metrics("real_scores"), ROWS)
    affine_benchmark.write_json(layout.metrics("affine_accuracy"),
                                {"synthetic": {"title": "Synthetic (1 video)", "sources": 1,
                                               **affine_benchmark.summarize({"klt": {"fog": [1.0]}})}})
    _stabilized_clip(storage, "a")
    return {k: str(v) for k, v in reports.notebook_parameters(layout, "tiny").items()}


def test_report_renders_tables_and_plots_and_fetches_nothing(tmp_path, browser_context):
    from pipeline.core.layout import REPORT_NOTEBOOK, Layout
    from pipeline.reporting import reports

    params = _report_inputs(tmp_path)
    out = Layout(tmp_path / "data")
    _, html = reports.run_notebook(REPORT_NOTEBOOK, params, ipynb_path=out.report_notebook, html_path=out.report_html)
    page = browser_context.new_page()
    requested: list[str] = []
    page.on("request", lambda request: requested.append(request.url))
    # anything not local is refused (and recorded above): the report must work offline
    page.route("**/*", lambda route: route.continue_() if route.request.url.startswith(("file:", "data:"))
               else route.abort())
    page.goto(html.as_uri(), wait_until="load")
    page.wait_for_timeout(500)
    page.screenshot(path=str(tmp_path / "report.png"), full_page=True)

    remote = [u for u in requested if not u.startswith(("file:", "data:"))]
    assert not remote, f"the report fetched from the network: {remote}"
    n_tables = page.locator("table").count()
    n_rows = page.locator("table tbody tr").count()
    # ours (7 metrics of Table 2, Tables 1, 4, 5, the empty list) and the paper's (4 + 1 + 1 + 1 + 2)
    assert n_tables >= 18 and n_rows >= 80, (n_tables, n_rows)
    images = page.eval_on_selector_all(
        "img", "imgs => imgs.map(i => [i.complete, i.naturalWidth, i.naturalHeight, i.src.slice(0, 22)])")
    assert len(images) >= 2, images  # the trajectory plot and the frame strip
    assert all(ok and w > 0 and h > 0 and src.startswith("data:image/png") for ok, w, h, src in images), images
    text = page.inner_text("body")
    for needle in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "paper Table 2", "Empty tables",
                   "No data here"):
        assert needle in text, needle
    # the strict JSON beside it parses in the browser's own JSON.parse
    tables_json = out.report_tables
    parsed = page.evaluate("text => Object.keys(JSON.parse(text)).length", tables_json.read_text())
    assert parsed == len(json.loads(tables_json.read_text()))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _graphql(port: int, query: str) -> dict:
    request = urllib.request.Request(f"http://127.0.0.1:{port}/graphql", data=json.dumps({"query": query}).encode(),
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def _wait_for_server(port: int, proc: subprocess.Popen, log: Path, timeout_s: float = 240.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"dagster dev exited ({proc.returncode}):\n{log.read_text()[-3000:]}")
        try:
            data = _graphql(port, "{ version }")
            if data.get("data", {}).get("version"):
                return
        except OSError:
            pass
        time.sleep(1.0)
    raise AssertionError(f"dagster dev did not answer on port {port} in {timeout_s:.0f} s:\n{log.read_text()[-3000:]}")


@pytest.fixture
def dagster_dev(tmp_path):
    """``dagster dev`` on the project's definitions, bound to 127.0.0.1 on a free port, over
    the embedded sample clips; stopped (its whole process group) afterwards."""
    dagster = Path(sys.executable).with_name("dagster")
    if not dagster.is_file():
        pytest.skip("no dagster executable beside this interpreter")
    port = _free_port()
    home = tmp_path / "dagster_home"
    home.mkdir()
    env = {**os.environ, "DAGSTER_HOME": str(home), "SYNTHSTAB_DATA": str(tmp_path / "data"),
           "SYNTHSTAB_REAL_VIDEOS": str(REPO / "assets" / "sample"), "DAGSTER_DISABLE_TELEMETRY": "1"}
    log = tmp_path / "dagster_dev.log"
    with log.open("w") as out:
        proc = subprocess.Popen([str(dagster), "dev", "-m", "pipeline.definitions", "-h", "127.0.0.1", "-p", str(port)],
                                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        _wait_for_server(port, proc, log)
        yield port
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        shutil.rmtree(home, ignore_errors=True)


def _dismiss_dialog(page) -> None:
    """Close the UI's first-visit newsletter dialog when it shows up (it covers the page)."""
    skip = page.get_by_role("button", name="Skip")
    try:
        skip.first.wait_for(timeout=5_000)
    except Exception:  # noqa: BLE001  (no dialog this time)
        return
    skip.first.click()
    skip.first.wait_for(state="hidden", timeout=10_000)


def test_dagster_dev_serves_the_asset_graph_with_every_group(tmp_path, dagster_dev, browser_context):
    port = dagster_dev
    nodes = _graphql(port, "{ assetNodes { assetKey { path } groupName } }")["data"]["assetNodes"]
    groups = {n["groupName"] for n in nodes}
    assert GROUPS <= groups, groups
    names = {n["assetKey"]["path"][-1] for n in nodes}
    assert {"real_videos", "metric_tables", "report", "affine_accuracy"} <= names

    page = browser_context.new_page()
    # only the local server: the UI must not need the network
    page.route("**/*", lambda route: route.continue_() if route.request.url.startswith(
        (f"http://127.0.0.1:{port}", "data:", "blob:")) else route.abort())
    page.goto(f"http://127.0.0.1:{port}/assets", wait_until="domcontentloaded")
    page.get_by_text("affine_accuracy").first.wait_for(timeout=120_000)
    _dismiss_dialog(page)
    page.screenshot(path=str(tmp_path / "dagster_assets.png"))
    page.goto(f"http://127.0.0.1:{port}/asset-groups", wait_until="domcontentloaded")
    for group in sorted(GROUPS):  # the lineage graph draws a box per group, named
        page.get_by_text(group, exact=True).first.wait_for(timeout=120_000)
    _dismiss_dialog(page)
    page.wait_for_timeout(1000)
    page.screenshot(path=str(tmp_path / "dagster_graph.png"))


def test_recording_opens_with_reruns_own_loader(tmp_path):
    """A recording written by the stabilizer, read back by rerun's loader; its entities listed."""
    pytest.importorskip("rerun")
    from pipeline.reporting import recording
    from tests.reporting.test_reports import _stabilized_clip

    _stabilized_clip(tmp_path / "data", "a")
    folder = tmp_path / "data" / "stabilized" / "a"
    rrd = tmp_path / "a.rrd"
    from pipeline.stabilizer.driver import stabilize_video

    result = stabilize_video(folder / "input.mp4", folder / "again.mp4", motion_method="klt")
    recording.record_stabilization(rrd, result, folder / "input.mp4", folder / "again.mp4", width=160)
    entities = recording.read_recording(rrd)
    n = result.track.n_frames
    assert entities["video/input"] == n and entities["video/output"] == n
    for p in recording.PARAMS:
        assert entities[f"trajectory/{p}/raw"] == n and entities[f"trajectory/{p}/smooth"] == n
    series = recording.read_scalars(rrd, "trajectory/tx/smooth")
    assert series.shape == (n,)
