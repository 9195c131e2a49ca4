"""The clinician's web view: pages over a real database (TestClient), the loopback and Host rules,
and end to end in Debian's Chromium with Playwright (patient list -> patient -> report, summary
printed to PDF on one page)."""

import datetime as dt
import os
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from _browser import ARGS, CHROMIUM, needs_chromium
from pacavatar.clinic import db, store, web
from pacavatar.clinic.assessment import ESTIMATE_KEYS
from pacavatar.ui.webguard import WebGuard


@pytest.fixture
def filled(tmp_path):
    eng = db.open_db(f"sqlite:///{tmp_path / 'c.db'}")
    store.add_patient(eng, "p1", name="Ana <b>Lopez</b>")
    store.add_patient(eng, "p2")
    report = tmp_path / "report.html"
    report.write_text("<html><body><h1 id=rep>Session report</h1></body></html>")
    t0 = dt.datetime(2026, 3, 2, 9, 0, tzinfo=dt.UTC)
    with db.session(eng) as s, s.begin():
        for i in range(6):
            est = {
                k: {"value": 0.05 + 0.002 * i, "ci95": [0.045 + 0.002 * i, 0.055 + 0.002 * i], "unit": "m"}
                for k in ESTIMATE_KEYS
            }
            est["tremor_hz"] = {"value": None, "ci95": [None, None], "unit": "Hz", "note": "no tremor"}
            s.add(
                db.SessionRecord(
                    patient_id="p1",
                    started_at=t0 + dt.timedelta(days=7 * i),
                    settings={},
                    calibration={},
                    metrics={"rms_m": 0.03},
                    estimates=est,
                    report_path=str(report) if i == 5 else "",
                )
            )
    yield eng
    eng.dispose()


def test_pages(filled):
    c = TestClient(web.create_app(filled))
    r = c.get("/")
    assert r.status_code == 200 and "p1" in r.text and "p2" in r.text
    assert "<b>Lopez</b>" not in r.text and "&lt;b&gt;Lopez" in r.text  # escaped
    r = c.get("/patients/p1")
    assert r.status_code == 200 and r.text.count("<svg") == len(web.PLOT_KEYS) and "/sessions/" in r.text
    import re

    assert not re.search(r'(src|href)="(https?:)?//', r.text)  # nothing fetched from elsewhere
    r = c.get("/patients/p1/summary")
    assert r.status_code == 200 and "@media print" in r.text and "no tremor" in r.text
    sid = store.patient_sessions(filled, "p1")[-1].id
    assert "Session report" in c.get(f"/sessions/{sid}/report").text
    assert c.get(f"/sessions/{sid - 1}/report").status_code == 404  # none recorded
    assert c.get("/patients/nobody").status_code == 404
    js = c.get("/api/patients/p1/assess").json()
    assert js["latest"]["estimates"]["rom_left_m"]["value"] == pytest.approx(0.06)


def test_the_guard_refuses_other_hosts_and_every_post(filled):
    guard = WebGuard("127.0.0.1", 8090)
    c = TestClient(web.create_app(filled, guard), base_url="http://127.0.0.1:8090")
    assert c.get("/").status_code == 200
    assert c.get("/", headers={"Host": "evil.example:8090"}).status_code == 403
    assert c.post("/", json={}, headers={"Origin": "http://evil.example"}).status_code == 403


def test_a_non_loopback_bind_needs_insecure(capsys, tmp_path):
    assert web.main(["--host", "0.0.0.0", "--port", "0", "--db", f"sqlite:///{tmp_path / 'x.db'}"]) == 2
    assert "--insecure" in capsys.readouterr().err
    assert not (tmp_path / "x.db").exists()


@pytest.mark.slow
@needs_chromium
def test_in_chromium(filled, tmp_path):
    from playwright.sync_api import sync_playwright

    from pacavatar.ui.server import ServerThread

    guard = WebGuard()
    server = ServerThread(web.create_app(filled, guard), host="127.0.0.1", port=0).start()
    guard.bind("127.0.0.1", server.port)
    shots = Path(os.environ.get("PACAVATAR_SCREENSHOT_DIR", tmp_path))
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            requests = []
            page.on("request", lambda r: requests.append(r.url))
            page.goto(server.url)
            assert page.locator("#patients tbody tr").count() == 2
            page.click("text=p1")
            page.wait_for_selector(".plot svg")
            assert page.locator(".plot svg").count() == len(web.PLOT_KEYS)
            assert page.locator("#sessions tbody tr").count() == 6
            page.screenshot(path=str(shots / "clinic_patient.png"), full_page=True)
            page.click("a.report")
            page.wait_for_selector("#rep")
            page.go_back()
            page.click("text=Printable summary")
            page.wait_for_selector("#summary")
            assert page.locator("#summary tbody tr").count() == len(web.PLOT_KEYS)
            page.emulate_media(media="print")
            assert page.locator("nav").is_hidden() and page.locator("button").is_hidden()
            pdf = page.pdf(format="A4")
            page.screenshot(path=str(shots / "clinic_summary_print.png"), full_page=True)
            browser.close()
        assert pdf.count(b"/Type /Page") - pdf.count(b"/Type /Pages") == 1, "the summary must print on one page"
        assert all(u.startswith(server.url) for u in requests), [u for u in requests if not u.startswith(server.url)]
    finally:
        server.stop()
