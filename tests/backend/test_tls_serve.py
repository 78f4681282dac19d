"""`genu serve` on a clinic network: HTTPS with a certificate (self-signed for a demo), and plain
HTTP beyond loopback refused with a clear message."""

from __future__ import annotations

import socket
import ssl
import threading
import time
from pathlib import Path

import httpx
import pytest
import uvicorn

from backend import serve
from backend.app import create_app
from backend.serve import uvicorn_options
from backend.tls import check_exposure, make_self_signed
from controller.errors import ConfigurationError
from tests.backend.conftest import settings_for


def test_serving_beyond_loopback_without_tls_is_refused(tmp_path: Path, capsys) -> None:
    code = serve.main(["--host", "0.0.0.0", "--db", str(tmp_path / "g.sqlite"), "--no-controller"])
    assert code == 2
    err = capsys.readouterr().err
    assert "plain HTTP: refused" in err and "--tls-cert" in err and "--self-signed" in err
    for host in ("127.0.0.1", "::1", "localhost"):
        check_exposure(settings_for(tmp_path, host=host))
    with pytest.raises(ConfigurationError, match="both"):
        check_exposure(settings_for(tmp_path, host="10.1.2.3", tls_cert_path=tmp_path / "c.pem"))


def test_https_with_a_self_signed_certificate(tmp_path: Path) -> None:
    cert, key = make_self_signed(tmp_path / "tls", "10.1.2.3")
    assert oct(key.stat().st_mode & 0o777) == "0o600"
    settings = settings_for(tmp_path, host="10.1.2.3", tls_cert_path=cert, tls_key_path=key)
    check_exposure(settings)  # beyond loopback with TLS: allowed
    app = create_app(settings, pump=False)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", **uvicorn_options(settings)))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        while not server.started:
            time.sleep(0.01)
        port = sock.getsockname()[1]
        context = ssl.create_default_context(cafile=str(cert))
        # A guard against a hang, not a time limit: the handshake and first request to the server
        # thread took over httpx's default 5 s on a loaded two-core machine.
        with httpx.Client(verify=context, timeout=60) as client:
            response = client.get(f"https://localhost:{port}/api/health")
        assert response.status_code == 200
        assert response.headers["strict-transport-security"].startswith("max-age=")
        assert "server" not in response.headers  # no version banner
        with pytest.raises(httpx.HTTPError):  # and no plain HTTP on the same port
            httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5)
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        app.state.services.store.close()
