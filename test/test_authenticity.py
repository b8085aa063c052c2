"""What the graph's nodes publish about themselves is signed with the run's key (issue 22, item 5), ROS-free."""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
from types import SimpleNamespace

from fliptail_sim import wire


def _status(key: bytes | None, values: dict, name: str = "fliptail/simulator", message: str = "running"):
    pairs = wire.signed_pairs(key, name, message, wire.encode_values(values))
    return SimpleNamespace(name=name, message=message, values=[SimpleNamespace(key=k, value=v) for k, v in pairs])


def test_a_signed_status_verifies_and_any_change_breaks_it():
    key = secrets.token_bytes(16)
    st = _status(key, {"speed": 0.3, "sim_time": 12.0})
    assert wire.status_signed(key, st)
    assert wire.decode_values(st.values) == {"speed": 0.3, "sim_time": 12.0}  # the signature is not a value
    assert not wire.status_signed(secrets.token_bytes(16), st)  # another run's key
    assert not wire.status_signed(key, _status(None, {"speed": 0.3, "sim_time": 12.0}))  # unsigned
    for change in ("value", "message", "name"):
        forged = _status(key, {"speed": 0.3, "sim_time": 12.0})
        if change == "value":
            forged.values[0] = SimpleNamespace(key="speed", value=wire.encode_value(9.99))
        elif change == "message":
            forged.message = "forged"
        else:
            forged.name = "fliptail/other"
        assert not wire.status_signed(key, forged), change


def test_the_run_key_file_is_private_and_dies_with_its_run(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    monkeypatch.delenv(wire.COMMAND_KEY_ENV, raising=False)
    key_hex = secrets.token_hex(16)
    path = wire.write_run_key(77, key_hex)
    assert path.stat().st_mode & 0o777 == 0o600 and path.parent.stat().st_mode & 0o777 == 0o700
    assert wire.read_run_key(77) == bytes.fromhex(key_hex)
    assert wire.read_run_key(78) is None
    os.chmod(path, 0o644)  # readable by others: not trusted
    assert wire.read_run_key(77) is None
    os.chmod(path, 0o600)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    path.write_text(f"{dead.stdout.strip()} {key_hex}\n")  # left by a run that was killed
    assert wire.read_run_key(77) is None
    monkeypatch.setenv(wire.COMMAND_KEY_ENV, key_hex)  # a child of the run has it in its environment
    assert wire.read_run_key(77) == bytes.fromhex(key_hex)
    wire.remove_run_key(77, secrets.token_hex(16))  # another run's key: left alone
    assert path.exists()
    wire.remove_run_key(77, key_hex)
    assert not path.exists()
