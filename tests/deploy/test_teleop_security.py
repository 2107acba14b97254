"""The teleop server off loopback: TLS or a loudly named opt-out, the token for the page as well
as the WebSocket (query on the first load, then a cookie), the printed URL with the token masked,
and the options that reach the server from `cwi teleop` and `cwi sim2sim --commands teleop`."""

from __future__ import annotations

import datetime
import json
import shutil
import socket
import ssl
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from cwi.deploy.teleop import TeleopOptions, open_source, run_teleop
from cwi.deploy.teleop.mapping import TeleopConfig
from cwi.deploy.teleop.server import PAGE_COOKIE, TeleopServer
from cwi.deploy.teleop.testing import scripted_message, synthetic_metadata

TOKEN = "s3cret-Token"


@pytest.fixture(scope="module")
def config() -> TeleopConfig:
  return TeleopConfig.from_metadata(synthetic_metadata())


def make_cert(folder: Path) -> tuple[Path, Path]:
  """A self-signed certificate for localhost: with `cryptography` if installed, else openssl;
  skips the test when neither is there."""
  cert, key = folder / "cert.pem", folder / "key.pem"
  try:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID
  except ImportError:
    if shutil.which("openssl") is None:
      pytest.skip("TLS tests need the cryptography package or openssl to make a certificate")
    subprocess.run(
      ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
       "/CN=localhost", "-keyout", str(key), "-out", str(cert)],
      check=True, capture_output=True,
    )  # fmt: skip
    return cert, key
  private = ec.generate_private_key(ec.SECP256R1())
  name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "localhost")])
  now = datetime.datetime.now(datetime.UTC)
  certificate = (
    x509.CertificateBuilder()
    .subject_name(name)
    .issuer_name(name)
    .public_key(private.public_key())
    .serial_number(x509.random_serial_number())
    .not_valid_before(now - datetime.timedelta(minutes=5))
    .not_valid_after(now + datetime.timedelta(days=1))
    .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost")]), critical=False)
    .sign(private, hashes.SHA256())
  )
  cert.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
  key.write_bytes(
    private.private_bytes(
      serialization.Encoding.PEM,
      serialization.PrivateFormat.PKCS8,
      serialization.NoEncryption(),
    )
  )
  return cert, key


@pytest.fixture(scope="module")
def cert(tmp_path_factory) -> tuple[Path, Path]:
  return make_cert(tmp_path_factory.mktemp("tls"))


def client_context(cert: Path) -> ssl.SSLContext:
  context = ssl.create_default_context(cafile=str(cert))
  context.check_hostname = False  # the server binds 0.0.0.0, the client dials 127.0.0.1
  return context


def wait_for(predicate, timeout: float = 3.0) -> None:
  deadline = time.monotonic() + timeout
  while not predicate():
    if time.monotonic() > deadline:
      raise AssertionError("condition not met in time")
    time.sleep(0.005)


def get(url: str, context: ssl.SSLContext | None = None, cookie: str = ""):
  """(status, headers, body) of a GET, HTTP errors included."""
  request = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
  try:
    with urllib.request.urlopen(request, timeout=5, context=context) as reply:
      return reply.status, reply.headers, reply.read()
  except urllib.error.HTTPError as error:
    return error.code, error.headers, error.read()


def test_off_loopback_needs_tls_or_the_loud_opt_out(config, cert):
  with pytest.raises(ValueError, match="needs TLS") as error:
    TeleopServer(config, host="0.0.0.0", port=0, token=TOKEN)
  assert "--certfile" in str(error.value) and "--insecure-no-tls" in str(error.value)
  # The opt-out is accepted, and says what it costs where the operator looks.
  with (
    pytest.warns(UserWarning, match="in clear"),
    TeleopServer(config, host="0.0.0.0", port=0, token=TOKEN, insecure_no_tls=True) as server,
  ):
    assert server.url.startswith("http://") and "in clear" in server.warning
  # With a certificate: https and wss, and no warning.
  with TeleopServer(
    config, host="0.0.0.0", port=0, token=TOKEN, certfile=str(cert[0]), keyfile=str(cert[1])
  ) as server:
    assert server.url.startswith("https://") and server.ws_url.startswith("wss://")
    assert server.warning == ""
    with connect(server.ws_url, ssl=client_context(cert[0])) as ws:
      ws.send(json.dumps(scripted_message(time.monotonic())))
      wait_for(lambda: server.counters["received"] == 1)
  # Loopback stays plain http with no flags at all (the newcomer's default).
  with TeleopServer(config, port=0) as server:
    assert server.url.startswith("http://localhost:") and server.warning == ""
  with pytest.raises(ValueError, match="both --certfile and --keyfile"):
    TeleopServer(config, port=0, certfile=str(cert[0]))


def test_the_server_sends_no_tls_session_tickets(config, cert):
  """A TLS 1.3 server sends its session tickets after the handshake; a client that reads its
  socket in one thread while another writes the upgrade request (websockets' sync client, any
  threaded bridge script) can then lose that request and wait forever: 2 hangs in 100 connects
  on a loaded 2-core machine, 0 in 200 without tickets. One long-lived client gains nothing
  from resuming a session, so the server issues none."""
  context = client_context(cert[0])
  context.minimum_version = ssl.TLSVersion.TLSv1_3
  with (
    TeleopServer(
      config, host="0.0.0.0", port=0, token=TOKEN, certfile=str(cert[0]), keyfile=str(cert[1])
    ) as server,
    socket.create_connection(("127.0.0.1", server.port), timeout=5) as raw,
    context.wrap_socket(raw) as tls,
  ):
    tls.sendall(f"GET /?token={TOKEN} HTTP/1.1\r\nHost: localhost\r\n\r\n".encode())
    assert tls.recv(64).startswith(b"HTTP/1.1 200")  # the tickets, if any, came before this
    assert tls.session is not None and not tls.session.has_ticket


def test_the_page_needs_the_token_then_a_cookie_carries_it(config, cert):
  context = client_context(cert[0])
  with TeleopServer(
    config, host="0.0.0.0", port=0, token=TOKEN, certfile=str(cert[0]), keyfile=str(cert[1])
  ) as server:
    base = f"https://127.0.0.1:{server.port}"
    for path in ("/", "/index.html", "/teleop.js", "/?token=wrong", "/?test=1", "/?token="):
      status, _, body = get(base + path, context)
      assert status == 403, path
      assert b"teleop.js" not in body and b"immersive-vr" not in body
    assert server.counters["refused"] == 6
    status, headers, body = get(f"{base}/?token={TOKEN}&test=1", context)
    assert status == 200 and b"teleop.js" in body
    cookie = headers["Set-Cookie"]
    for attribute in ("HttpOnly", "SameSite=Strict", "Secure", "Path=/"):
      assert attribute in cookie, cookie
    assert TOKEN not in cookie  # the browser keeps a derived value, not the secret itself
    session = cookie.split(";")[0]
    assert session.startswith(f"{PAGE_COOKIE}=")
    # The page's script, a reload without the query, and the WebSocket: the cookie is enough.
    status, _, body = get(f"{base}/teleop.js", context, cookie=session)
    assert status == 200 and b"immersive-vr" in body
    assert get(f"{base}/", context, cookie=session)[0] == 200
    assert get(f"{base}/", context, cookie=f"{PAGE_COOKIE}=forged")[0] == 403
    ws_base = f"wss://127.0.0.1:{server.port}/ws"
    cookie_header = {"Cookie": session}
    with connect(ws_base, ssl=context, additional_headers=cookie_header) as ws:
      ws.send(json.dumps(scripted_message(time.monotonic())))
      wait_for(lambda: server.counters["received"] == 1)
    with (
      pytest.raises(InvalidStatus) as refused,
      connect(ws_base, ssl=context, additional_headers={"Cookie": f"{PAGE_COOKIE}=forged"}),
    ):
      pass
    assert refused.value.response.status_code == 403


def test_the_printed_url_masks_the_token(config, tmp_path):
  with TeleopServer(config, port=0, token=TOKEN) as server:
    assert TOKEN not in server.url and "token=" in server.url
    # Unmasked only on request (tests, a launcher that hands it to the browser itself).
    assert server.page_url(reveal_token=True).endswith(f"/?token={TOKEN}")
  policy = tmp_path / "policy.json"
  policy.write_text(json.dumps(synthetic_metadata()))
  lines: list[str] = []
  run_teleop(
    TeleopOptions(policy=str(policy), port=0, token=TOKEN, duration_s=0.1), log=lines.append
  )
  assert lines and not any(TOKEN in line for line in lines)
  assert "token=" in lines[0]


def test_the_options_reach_the_server(config, tmp_path, cert):
  policy = tmp_path / "policy.json"
  policy.write_text(json.dumps(synthetic_metadata()))
  network = {"policy": str(policy), "host": "0.0.0.0", "port": 0, "token": TOKEN}
  with pytest.raises(ValueError, match="needs TLS"):
    open_source(TeleopOptions(**network))
  with pytest.warns(UserWarning, match="in clear"):
    open_source(TeleopOptions(**network, insecure_no_tls=True)).close()
  tls = {"certfile": str(cert[0]), "keyfile": str(cert[1])}
  source = open_source(TeleopOptions(**network, **tls))
  assert source.url.startswith("https://")
  source.close()


def test_sim2sim_passes_the_options_on(tmp_path, cert):
  from cwi.deploy.commands import DeployCommand
  from cwi.deploy.sim2sim import Sim2simOptions, make_source

  policy = tmp_path / "policy.json"  # the teleop reads only its teleop fields
  policy.write_text(json.dumps(synthetic_metadata()))
  nominal = DeployCommand(loco=[0.0, 0.0, 0.0, 0.8], head=[0.0, 0.0], hand_keypoints=[0.0] * 18)
  network = {"export": str(tmp_path), "commands": "teleop", "teleop_port": 0}
  network |= {"teleop_host": "0.0.0.0", "teleop_token": TOKEN}

  def source(**extra):  # the script limits (the PolicyFile) are not read for teleop
    return make_source(Sim2simOptions(**network, **extra), policy, None, nominal)

  with pytest.raises(ValueError, match="needs TLS"):
    source()
  with pytest.warns(UserWarning, match="in clear"):
    source(teleop_insecure_no_tls=True).close()
  server = source(teleop_certfile=str(cert[0]), teleop_keyfile=str(cert[1]))
  assert server.url.startswith("https://") and TOKEN not in server.url
  server.close()
