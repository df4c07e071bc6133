"""Serial (line console) transport against a real pty with a thread playing the firmware (conftest.PtyFirmware)."""
import os
import threading
import time

import pytest

from isas_crawler import Crawler, errors


def test_drive_over_a_pty(pty_firmware):
    fw = pty_firmware(banner=b"\x00\xffboot chatter\r\n  \n{not json\n")
    with Crawler.connect(f"serial://{fw.path}", timeout=2.0) as c:
        r = c.sonar(2, 5)
        assert len(r.raw) == 5 and r.value == pytest.approx(fw.sketch.true_ranges()[2], abs=0.02)
        assert c.forward().done == 1
        assert c.call("status")["fw"] == "sim"
        with pytest.raises(errors.ArgumentError):
            c.call("US,7,1")  # refused before sending
    # after the MOVE, Crawler.move reads the robot's clock (STATUS) until the yaw sum has settled (settle_yaw)
    assert fw.lines[:2] == ["US,2,5", "MOVE,-60,0,0,0,100,1"] and len(fw.lines) >= 5
    assert set(fw.lines[2:]) == {"STATUS"}


def test_silence_times_out_and_reads_are_retried(pty_firmware):
    fw = pty_firmware()
    fw.mute = {"US", "MOVE"}
    c = Crawler.connect(fw.path, timeout=0.2, retries=2, gait_time_factor=0)  # MOVE: no time for the gait
    with pytest.raises(errors.CrawlerTimeout):
        c.sonar(0, 1)
    assert fw.lines.count("US,0,1") == 3
    with pytest.raises(errors.CrawlerTimeout):
        c.forward()
    assert fw.lines.count("MOVE,-60,0,0,0,100,1") == 1  # a move whose fate is unknown is not sent again
    c.close()


def test_a_late_reply_does_not_answer_the_next_command(pty_firmware):
    fw = pty_firmware()
    fw.delay = {"US": 0.5}
    c = Crawler.connect(fw.path, timeout=0.2, retries=0)
    with pytest.raises(errors.CrawlerTimeout):
        c.sonar(1, 2)
    fw.delay = {"IMU": 0.5}
    with pytest.raises(errors.CrawlerTimeout):
        c.imu()                        # the late US reply arrives meanwhile: not taken for the IMU
    fw.delay = {}
    st = c.status()                    # ... nor the late IMU reply for the STATUS
    assert st.fw == "sim" and fw.lines == ["US,1,2", "IMU", "STATUS"]
    c.close()


def wait_for(cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def test_stop_and_status_while_a_gait_runs(pty_firmware):
    fw = pty_firmware(move_s=30.0)  # STOP ends it
    c = Crawler.connect(fw.path, timeout=2.0)
    c.queue("forward")
    c.queue("turn_left")
    out = {}
    worker = threading.Thread(target=lambda: out.setdefault("results", c.execute()))
    worker.start()
    wait_for(lambda: "MOVE,-60,0,0,0,100,1" in fw.lines)
    assert c.status().fw == "sim"          # answered at once while the MOVE waits
    with pytest.raises(errors.Busy):
        c.sonar(0, 1)
    assert c.stop() == {"stop": True, "was": "moving"}
    worker.join(timeout=5)
    assert out["results"] == []            # the stopped motion and the rest stay queued
    assert c.queued == [("forward", 1), ("turn_left", 1)]
    c.close()


def test_reconnect_after_the_port_disappears(pty_firmware, tmp_path):
    fw1 = pty_firmware()
    link = tmp_path / "ttyCRAWLER"  # like a udev symlink that follows the re-enumerated USB device
    os.symlink(fw1.path, link)
    c = Crawler.connect(f"serial://{link}", timeout=1.0, retries=1)
    assert c.status().fw == "sim"
    fw1.close()                             # unplugged
    c.retries = 0  # (a retry would reopen the dead path, which another process's new pty may reuse meanwhile)
    with pytest.raises(errors.LinkError):
        c.forward()
    c.retries = 1
    fw2 = pty_firmware()
    os.remove(link)
    os.symlink(fw2.path, link)              # plugged in again
    assert c.sonar(0, 1).value is not None  # reopened on the next command
    c.close()


def test_open_failure_is_a_link_error(tmp_path):
    with pytest.raises(errors.LinkError, match="cannot open") as e:
        Crawler.connect(f"serial://{tmp_path}/nothing", timeout=0.3)
    assert e.value.not_executed


def test_baud_rate_in_the_url(pty_firmware):
    fw = pty_firmware()
    c = Crawler.connect(f"serial://{fw.path}?baudrate=250000", timeout=2.0)
    assert c.transport.baudrate == 250000 and c.transport._ser.baudrate == 250000
    assert c.status().fw == "sim"
    c.close()
    with pytest.raises(errors.LinkError, match="baudrate"):
        Crawler.connect(f"serial://{fw.path}?parity=E")


def test_unknown_target_and_twin_env(monkeypatch):
    with pytest.raises(errors.LinkError, match="unknown target"):
        Crawler.connect("ftp://x")
    monkeypatch.delenv("ISAS_TWIN_URL", raising=False)
    with pytest.raises(errors.LinkError, match="ISAS_TWIN_URL"):
        Crawler.connect("twin-url")
    with pytest.warns(DeprecationWarning, match="'twin' is now 'twin-url'"), \
            pytest.raises(errors.LinkError, match="ISAS_TWIN_URL"):
        Crawler.connect("twin")  # its name until 0.1 (docs/interfaces.md): still the running twin, with a warning
