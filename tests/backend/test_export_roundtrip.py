"""Exports read back and compared with the recorded samples; pseudonymised variants carry no identity."""

from __future__ import annotations

import csv
import io
import json
import math
import zipfile

import ezc3d
import numpy as np
import pyarrow.parquet as pq
import pytest

from backend.context import Role
from backend.export.c3d_export import ANALOG_CHANNELS
from controller.link.messages import TelemetrySample

N_SAMPLES = 700


@pytest.fixture
def recorded(env):
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, first_name="Joana", last_name="Zimmermann", record_number="MRN-77")
    sid = env.start_session(client, patient["id"])
    env.controller.fault = ""
    made = env.controller.produce(N_SAMPLES)
    env.pump()
    client.post(f"/api/sessions/{sid}/events", json={"text": "Joana felt well"})
    client.post(f"/api/sessions/{sid}/stop")
    return client, sid, made


def test_csv_round_trip_with_units_in_header(recorded) -> None:
    client, sid, made = recorded
    response = client.get(f"/api/sessions/{sid}/export/csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(response.text)))
    header = rows[0]
    assert header[:3] == ["seq [1]", "t_s [s]", "unix_time_s [s]"] and "measured_torque_nm [N m]" in header
    names = [h.split(" [")[0] for h in header]
    assert names == list(TelemetrySample.field_names())
    assert len(rows) == 1 + N_SAMPLES
    for row, sample in zip(rows[1:], made, strict=True):
        for name, text in zip(names, row, strict=True):
            value = getattr(sample, name)
            if isinstance(value, bool):
                assert int(text) == int(value)
            elif isinstance(value, float):
                assert float(text) == value  # repr round-trips exactly
            elif isinstance(value, int):
                assert int(text) == value
            else:
                assert text == value


def test_parquet_round_trip_exact(recorded) -> None:
    client, sid, made = recorded
    response = client.get(f"/api/sessions/{sid}/export/parquet")
    table = pq.read_table(io.BytesIO(response.content))
    assert table.num_rows == N_SAMPLES and table.column_names == list(TelemetrySample.field_names())
    assert table.schema.field("knee_angle_rad").metadata[b"unit"] == b"rad"
    back = [TelemetrySample(**row) for row in table.to_pylist()]
    assert back == made


def test_c3d_round_trip(recorded, tmp_path) -> None:
    client, sid, made = recorded
    response = client.get(f"/api/sessions/{sid}/export/c3d")
    path = tmp_path / "s.c3d"
    path.write_bytes(response.content)
    c3d = ezc3d.c3d(str(path))
    assert c3d["parameters"]["ANALOG"]["RATE"]["value"][0] == pytest.approx(200.0, rel=1e-3)
    labels = list(c3d["parameters"]["ANALOG"]["LABELS"]["value"])
    assert labels == list(ANALOG_CHANNELS)
    analogs = c3d["data"]["analogs"][0]
    assert analogs.shape == (len(ANALOG_CHANNELS), N_SAMPLES)
    for i, name in enumerate(ANALOG_CHANNELS):
        expected = np.array([float(getattr(s, name)) for s in made])
        # C3D stores float32.
        np.testing.assert_allclose(
            analogs[i], expected, rtol=1e-6, atol=1e-5 * max(1.0, np.abs(expected).max())
        )
    knee = c3d["data"]["points"][0, 0, :]
    np.testing.assert_allclose(knee, [math.degrees(s.knee_angle_rad) for s in made], rtol=1e-5, atol=1e-4)
    assert "KneeAngles" in c3d["parameters"]["POINT"]["ANGLES"]["value"]


def test_json_metadata_and_pseudonymised_variant(recorded) -> None:
    client, sid, _ = recorded
    full = client.get(f"/api/sessions/{sid}/export/json").json()
    assert full["patient"]["last_name"] == "Zimmermann" and full["session"]["id"] == sid
    assert full["metrics"]["sample_count"] == N_SAMPLES
    assert [p["stiffness_nm_per_rad"] for p in full["schedule_version"]["phases"]] == [100, 25]
    pseudo_response = client.get(f"/api/sessions/{sid}/export/json", params={"pseudonymised": True})
    text = pseudo_response.text
    for identity in ("Zimmermann", "Joana", "MRN-77", "1961-04-02", "prefers morning"):
        assert identity not in text, identity
    pseudo = json.loads(text)
    assert pseudo["patient"]["pseudonym"].startswith("P-") and pseudo["patient"]["age_years_at_session"] >= 60
    assert pseudo["patient"]["diagnosis"] == full["patient"]["diagnosis"]
    assert "MRN-77" not in pseudo_response.headers["content-disposition"]
    again = client.get(f"/api/sessions/{sid}/export/json", params={"pseudonymised": True}).json()
    assert again["patient"]["pseudonym"] == pseudo["patient"]["pseudonym"]  # stable


def test_pdf_and_zip_of_everything(recorded) -> None:
    client, sid, made = recorded
    pdf = client.get(f"/api/sessions/{sid}/export/pdf")
    assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF") and len(pdf.content) > 20_000
    bundle = zipfile.ZipFile(
        io.BytesIO(client.get(f"/api/sessions/{sid}/export/zip", params={"pseudonymised": True}).content)
    )
    names = sorted(n.rsplit(".", 1)[1] for n in bundle.namelist())
    assert names == ["c3d", "csv", "json", "parquet", "pdf"]
    member = next(n for n in bundle.namelist() if n.endswith(".parquet"))
    assert pq.read_table(io.BytesIO(bundle.read(member))).num_rows == len(made)
    meta = json.loads(bundle.read(next(n for n in bundle.namelist() if n.endswith(".json"))))
    assert meta["pseudonymised"] is True and "last_name" not in meta["patient"]
    assert all("MRN-77" not in n for n in bundle.namelist())


def test_exports_are_audited(env, recorded) -> None:
    client, sid, _ = recorded
    client.get(f"/api/sessions/{sid}/export/csv")
    actions = [(r["action"], r["target_id"]) for r in env.svc.store.query_all("SELECT * FROM audit_log")]
    assert ("export.csv", sid) in actions


def test_empty_session_exports(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    sid = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()["id"]
    for fmt in ("csv", "parquet", "json", "pdf", "zip"):
        assert client.get(f"/api/sessions/{sid}/export/{fmt}").status_code == 200, fmt
    assert client.get(f"/api/sessions/{sid}/export/c3d").status_code == 409
    assert client.get(f"/api/sessions/{sid}/export/xls").status_code == 422


def test_long_session_c3d_is_split_into_parts_that_join_back(recorded, tmp_path, monkeypatch) -> None:
    import backend.export.c3d_export as c3d_export

    monkeypatch.setattr(c3d_export, "MAX_FRAMES", 300)  # C3D's real limit is 65535 frames per file
    client, sid, made = recorded
    response = client.get(f"/api/sessions/{sid}/export/c3d")
    assert response.headers["content-type"] == "application/zip"
    assert response.headers["content-disposition"].endswith(f"''genu-session-{sid}-MRN-77.c3d.zip")
    parts = zipfile.ZipFile(io.BytesIO(response.content))
    names = sorted(parts.namelist())
    assert [n[-10:] for n in names] == ["part01.c3d", "part02.c3d", "part03.c3d"]
    knee = []
    firsts = []
    for name in names:
        path = tmp_path / name
        path.write_bytes(parts.read(name))
        c3d = ezc3d.c3d(str(path))
        firsts.append(int(c3d["parameters"]["GENU"]["FIRST_SEQ"]["value"][0]))
        knee.extend(c3d["data"]["analogs"][0][ANALOG_CHANNELS.index("knee_angle_rad")])
    assert firsts == [0, 300, 600]
    np.testing.assert_allclose(knee, [s.knee_angle_rad for s in made], rtol=1e-6, atol=1e-7)
    bundle = zipfile.ZipFile(io.BytesIO(client.get(f"/api/sessions/{sid}/export/zip").content))
    assert sum(n.endswith(".c3d") for n in bundle.namelist()) == 3


@pytest.mark.parametrize("record_number", ["患者-1", "Łódź-2", "Иванов-3"])
def test_exports_in_any_script_are_named_by_rfc_6266_and_audited_once_sent(env, record_number) -> None:
    from email.message import Message
    from email.utils import collapse_rfc2231_value

    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, record_number=record_number)
    sid = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start")
    env.controller.produce(40)
    env.pump()
    client.post(f"/api/sessions/{sid}/stop")
    for fmt in ("csv", "parquet", "c3d", "json", "pdf", "zip"):
        response = client.get(f"/api/sessions/{sid}/export/{fmt}")
        assert response.status_code == 200, (fmt, response.text[:200])
        header = response.headers["content-disposition"]
        header.encode("ascii")  # an HTTP header in plain ASCII
        parsed = Message()  # the standard library's RFC 2231/5987 parser, not ours
        parsed["content-disposition"] = header
        params = parsed.get_params(header="content-disposition")
        extended = [value for name, value in params if name == "filename" and isinstance(value, tuple)]
        plain = [value for name, value in params if name == "filename" and isinstance(value, str)]
        assert [collapse_rfc2231_value(v) for v in extended] == [f"genu-session-{sid}-{record_number}.{fmt}"]
        assert len(plain) == 1 and plain[0].isascii() and plain[0].endswith(f".{fmt}")
    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log")]
    assert [a for a in actions if a.startswith("export.")] == [
        f"export.{fmt}" for fmt in ("csv", "parquet", "c3d", "json", "pdf", "zip")
    ]


def test_a_failed_export_leaves_no_audit_record(env, recorded, monkeypatch) -> None:
    import backend.export.csv_export as csv_export

    client, sid, _ = recorded

    def broken(source):  # type: ignore[no-untyped-def]
        yield b"seq\n"
        raise OSError("disk gone")

    monkeypatch.setattr(csv_export, "stream_csv", broken)
    import backend.export.router as router

    monkeypatch.setattr(router, "stream_csv", broken)
    with pytest.raises(OSError):
        client.get(f"/api/sessions/{sid}/export/csv")
    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log")]
    assert "export.csv" not in actions
