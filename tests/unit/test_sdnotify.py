"""sd_notify over a real AF_UNIX datagram socket, by path and in the abstract namespace."""

from __future__ import annotations

import os
import socket
import uuid

import pytest

from station.sdnotify import Notifier, notify_address, watchdog_interval_s


@pytest.fixture
def path_socket(tmp_path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = str(tmp_path / "notify.sock")
    sock.bind(path)
    sock.settimeout(2.0)
    yield path, sock
    sock.close()


@pytest.fixture
def abstract_socket():
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    name = f"stationd-test-{uuid.uuid4().hex}"
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    yield "@" + name, sock
    sock.close()


def test_ready_status_watchdog_stopping_by_path(path_socket):
    path, sock = path_socket
    n = Notifier({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready("API up")
    assert sock.recv(4096) == b"READY=1\nSTATUS=API up"
    assert n.status("measuring cycle 3")
    assert sock.recv(4096) == b"STATUS=measuring cycle 3"
    assert n.watchdog()
    assert sock.recv(4096) == b"WATCHDOG=1"
    assert n.stopping()
    assert sock.recv(4096) == b"STOPPING=1"


def test_abstract_namespace(abstract_socket):
    name, sock = abstract_socket
    n = Notifier({"NOTIFY_SOCKET": name})
    assert n.ready()
    assert sock.recv(4096) == b"READY=1"
    assert n.stopping("SIGTERM")
    assert sock.recv(4096) == b"STOPPING=1\nSTATUS=SIGTERM"


def test_unset_does_nothing():
    n = Notifier({})
    assert not n.enabled
    assert n.ready() is False
    assert n.watchdog() is False
    assert n.watchdog_s is None


def test_unreachable_socket_is_logged_not_raised(tmp_path, caplog):
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "missing.sock")})
    assert n.ready() is False
    assert "sd_notify" in caplog.text


def test_newline_in_value_sent_as_space(path_socket):
    path, sock = path_socket
    assert Notifier({"NOTIFY_SOCKET": path}).status("fault: two\nlines")
    assert sock.recv(4096) == b"STATUS=fault: two lines"


def test_address_forms():
    assert notify_address("") is None
    assert notify_address("/run/systemd/notify") == "/run/systemd/notify"
    assert notify_address("@abc") == b"\0abc"
    with pytest.raises(ValueError, match="NOTIFY_SOCKET"):
        notify_address("relative.sock")


def test_watchdog_interval_is_half_of_watchdog_usec():
    assert watchdog_interval_s({"WATCHDOG_USEC": "20000000"}) == 10.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(os.getpid())}) == (
        1.5
    )
    assert watchdog_interval_s({}) is None
    # the watchdog is meant for another process
    assert watchdog_interval_s({"WATCHDOG_USEC": "20000000", "WATCHDOG_PID": "1"}) is None
    with pytest.raises(ValueError, match="WATCHDOG_USEC"):
        watchdog_interval_s({"WATCHDOG_USEC": "ten"})
    with pytest.raises(ValueError, match="WATCHDOG_USEC"):
        watchdog_interval_s({"WATCHDOG_USEC": "0"})
    assert Notifier({"WATCHDOG_USEC": "8000000"}).watchdog_s == 4.0
