"""Host tuning on a fake sysfs/procfs tree: read, apply, roll back, restore, validate."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from service.errors import ConfigError
from service.nodes import host_tuning as ht


@pytest.fixture
def fake_host(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    rt = tmp_path / "proc/sys/kernel/sched_rt_runtime_us"
    hp = tmp_path / "sys/module/haltpoll/parameters/guest_halt_poll_ns"
    cpu_root = tmp_path / "sys/devices/system/cpu"
    cmdline = tmp_path / "proc/cmdline"
    for p, v in ((rt, "950000"), (hp, "0"), (cmdline, "quiet isolcpus=1 nohz_full=1 panic=1"),
                 (cpu_root / "cpuidle/current_driver", "haltpoll")):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(v + "\n")
    for cpu in (0, 1):
        for idx, (name, lat) in enumerate((("POLL", 0), ("C1", 2), ("C6", 85))):
            d = cpu_root / f"cpu{cpu}/cpuidle/state{idx}"
            d.mkdir(parents=True)
            (d / "name").write_text(name + "\n")
            (d / "latency").write_text(f"{lat}\n")
            (d / "disable").write_text("0\n")
    monkeypatch.setattr(ht, "RT_RUNTIME", rt)
    monkeypatch.setattr(ht, "HALT_POLL", hp)
    monkeypatch.setattr(ht, "CPU_ROOT", cpu_root)
    monkeypatch.setattr(ht, "CMDLINE", cmdline)
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    return tmp_path


def test_read_reports_every_setting(fake_host: Path) -> None:
    s = ht.HostSettings.read()
    assert s.cpus == [0, 1]
    assert s.rt_runtime_us == 950000 and s.halt_poll_ns == 0 and s.idle_driver == "haltpoll"
    assert [st.name for st in s.idle_states[1]] == ["POLL", "C1", "C6"]
    assert s.idle_states[1][2].latency_us == 85 and not s.idle_states[1][2].disabled
    assert s.boot == {"isolcpus": "1", "nohz_full": "1"}
    advice = " ".join(s.advice())
    assert "guest_halt_poll_ns is 0" in advice and "throttling is on" in advice and "[0, 1]" in advice
    assert "isolcpus" not in advice  # the boot options are there


def test_apply_then_restore_round_trip(fake_host: Path) -> None:
    old = ht.apply(ht.Tuning(halt_poll_us=1000.0, rt_throttle=False, poll_idle_cpus=(1,)))
    s = ht.HostSettings.read()
    assert s.halt_poll_ns == 1_000_000 and s.rt_runtime_us == -1
    assert [st.disabled for st in s.idle_states[1]] == [False, True, True]  # POLL stays
    assert [st.disabled for st in s.idle_states[0]] == [False, False, False]
    assert len(old) == 4 and old[str(ht.HALT_POLL)] == "0"
    path = fake_host / "saved.json"
    ht.save(old, path)
    ht.restore(ht.load_saved(path))
    s = ht.HostSettings.read()
    assert s.halt_poll_ns == 0 and s.rt_runtime_us == 950000
    assert not any(st.disabled for rows in s.idle_states.values() for st in rows)


def test_a_failed_write_rolls_back_what_was_written(fake_host: Path) -> None:
    (ht.CPU_ROOT / "cpu1/cpuidle/state2/disable").unlink()  # unreadable: the apply fails there
    with pytest.raises(ht.HostTuningError, match="state2"):
        ht.apply(ht.Tuning(halt_poll_us=500.0, poll_idle_cpus=(1,)))
    s = ht.HostSettings.read()
    assert s.halt_poll_ns == 0  # written first, then put back
    assert not s.idle_states[1][1].disabled


def test_bad_tunings_are_rejected_before_any_write(fake_host: Path) -> None:
    with pytest.raises(ConfigError, match="0-10000"):
        ht.apply(ht.Tuning(halt_poll_us=-5.0))
    with pytest.raises(ConfigError, match="CPU 7"):
        ht.apply(ht.Tuning(rt_throttle=False, poll_idle_cpus=(7,)))
    assert ht.HostSettings.read().rt_runtime_us == 950000
    ht.HALT_POLL.unlink()
    with pytest.raises(ht.HostTuningError, match="not a haltpoll guest"):
        ht.apply(ht.Tuning(halt_poll_us=100.0))


def test_saved_files_are_validated(fake_host: Path) -> None:
    bad = fake_host / "bad.json"
    bad.write_text('{"/etc/passwd": "x"}')
    with pytest.raises(ConfigError, match="host setting paths"):
        ht.load_saved(bad)
    bad.write_text("not json")
    with pytest.raises(ConfigError, match="cannot read"):
        ht.load_saved(bad)


def test_cli_reports_and_validates(fake_host: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from service.cli import main

    assert main(["host", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["halt_poll_ns"] == 0 and shown["rt_runtime_us"] == 950000
    saved = fake_host / "runs/saved.json"
    tune = ["host", "--tune", "--halt-poll-us", "250", "--rt-throttle", "off", "--save", str(saved)]
    assert main(tune) == 0
    out = capsys.readouterr().out
    assert "applied 2 settings" in out and "250000 ns" in out
    assert main(["host", "--restore", str(saved)]) == 0
    assert ht.HostSettings.read().halt_poll_ns == 0
    (fake_host / "bad.json").write_text("[]")
    assert main(["host", "--restore", str(fake_host / "bad.json")]) == 2
    assert "host setting paths" in capsys.readouterr().err
