"""Day one against the twin, end to end: the real OpenSSH server and client, provisioning, flashing over Wi-Fi
(run-avrdude) and USB (avrdude -c avr109 over the twin's USB pty), a second firmware build running, bad images
refused with the old firmware still answering, /data and /mailbox (issue 15)."""

import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import pytest
import requests

from hil_helpers import ROOT, close_twin, make_twin, twin_process
from isas_crawler.cli import main
from isas_crawler.deploy.image import APP_SECTION_BYTES, load_hex, to_hex
from isas_crawler.deploy.ssh import Remote

PROJECT_HEX = ROOT / ".pio" / "build" / "yun_debian" / "firmware.hex"
VARIANT = "0.1.0-dayone"
CONFIG_H = ROOT / "firmware" / "include" / "config.h"


def project_version():
    return re.search(r'#define FW_VERSION "([^"]+)"', CONFIG_H.read_text()).group(1)


@pytest.fixture(scope="module")
def variant_build(tmp_path_factory):
    """A second build of the firmware whose FW_VERSION differs (config.h edited in a copy of the project), started
    in the background as the module begins: it compiles while the first tests talk to the twin."""
    work = tmp_path_factory.mktemp("variant")
    shutil.copytree(ROOT / "firmware", work / "firmware")
    shutil.copy(ROOT / "platformio.ini", work)
    (work / "tools").mkdir()
    os.symlink(ROOT / "tools" / "platformio", work / "tools" / "platformio")
    config = work / "firmware" / "include" / "config.h"
    text = config.read_text()
    assert text.count(f'#define FW_VERSION "{project_version()}"') == 1
    config.write_text(text.replace(f'#define FW_VERSION "{project_version()}"', f'#define FW_VERSION "{VARIANT}"'))
    env = dict(os.environ, PLATFORMIO_CORE_DIR=str(ROOT / ".platformio"))
    log = open(work / "build.log", "w+")
    proc = subprocess.Popen([str(ROOT / ".venv" / "bin" / "pio"), "run", "-e", "yun_debian", "-d", str(work)],
                            env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    yield work, proc, log
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    log.close()


@pytest.fixture(scope="module")
def yun(variant_build):
    twin = make_twin(ssh_port=0, usb=True)
    yield twin
    close_twin(twin)


@pytest.fixture(scope="module")
def variant_hex(variant_build):
    """The second build's image, once its build is done."""
    work, proc, log = variant_build
    proc.wait(timeout=600)
    log.seek(0)
    assert proc.returncode == 0, log.read()[-2000:]
    return work / ".pio" / "build" / "yun_debian" / "firmware.hex"


def login(yun, tmp_path, password="arduino"):
    """The options crawler provision/flash take for the twin."""
    return ["--host", "127.0.0.1", "--ssh-port", str(yun.sshd.port), "--password", password,
            "--known-hosts", str(tmp_path / "known_hosts"), "--rest-url", yun.url]


def remote(yun, tmp_path, password="arduino"):
    return Remote("127.0.0.1", yun.sshd.port, password, known_hosts=str(tmp_path / "known_hosts"))


def fw(yun, password="arduino"):
    r = requests.get(f"{yun.url}/arduino/status", auth=("root", password), timeout=30)
    assert r.status_code == 200, r.text
    return r.json()["fw"]


def test_ssh_logs_root_into_the_yuns_sandbox_with_password_and_key(yun, tmp_path):
    out = remote(yun, tmp_path).run("id -u; cat /etc/config/arduino; ls /sbin; ls /etc/uci-defaults; "
                                    "test ! -e /etc/debian_version && echo not-the-host; echo x > /tmp/t").stdout
    lines = out.splitlines()
    assert lines[0] == "0"
    assert "option secure_rest_api 'true'" in out and "not-the-host" in out
    for tool in ("uci", "run-avrdude", "merge-sketch-with-bootloader.lua", "kill-bridge", "reset-mcu"):
        assert tool in lines
    assert (yun.yun.path / "tmp" / "t").read_text() == "x\n"
    # keys: what a user adds after the first login (the Yún's dropbear keeps them in /etc/dropbear)
    key = tmp_path / "id_ed25519"
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(key)], check=True)
    with open(yun.yun.authorized_keys, "a") as keys:
        keys.write(key.with_suffix(".pub").read_text())
    done = subprocess.run(["ssh", "-p", str(yun.sshd.port), "-i", str(key), "-o", "BatchMode=yes",
                           "-o", "IdentitiesOnly=yes", "-o", f"UserKnownHostsFile={tmp_path / 'known_hosts'}",
                           "root@127.0.0.1", "uci get arduino.@arduino[0].socket_timeout"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout == "5\n", done.stderr


def test_provision_open_then_password(yun, tmp_path, capsys):
    url = f"{yun.url}/arduino/status"
    assert main(["provision", *login(yun, tmp_path), "--rest", "open"]) == 0
    assert "REST open" in capsys.readouterr().out
    assert requests.get(url, timeout=30).status_code == 200
    assert main(["provision", *login(yun, tmp_path), "--rest", "password", "--new-password", "s3cret"]) == 0
    assert "HTTP 401 without a password, 403 with a wrong one, 200 with the new one" in capsys.readouterr().out
    assert requests.get(url, timeout=30).status_code == 401
    assert requests.get(url, auth=("root", "arduino"), timeout=30).status_code == 403
    assert requests.get(url, auth=("root", "s3cret"), timeout=30).status_code == 200
    assert main(["provision", *login(yun, tmp_path), "--rest", "password", "--new-password", "arduino"]) == 0
    assert requests.get(url, auth=("root", "arduino"), timeout=30).status_code == 200


def test_wrong_password_and_a_yun_without_its_tools(yun, tmp_path, capsys):
    before = yun.yun.config_path.read_text()
    assert main(["provision", *login(yun, tmp_path, "wrong"), "--rest", "open"]) == 4
    assert "login refused; check the password" in capsys.readouterr().err
    assert yun.yun.config_path.read_text() == before
    tool = yun.yun.path / "sbin" / "run-avrdude"
    tool.rename(tool.with_name("run-avrdude.away"))
    try:
        assert main(["flash", *login(yun, tmp_path), "--hex", str(PROJECT_HEX)]) == 5
        assert "lacks run-avrdude" in capsys.readouterr().err
    finally:
        tool.with_name("run-avrdude.away").rename(tool)
    assert fw(yun) == project_version()


def test_flash_over_wifi_then_a_second_build_runs(yun, tmp_path, variant_hex, capsys):
    assert main(["flash", *login(yun, tmp_path), "--hex", str(PROJECT_HEX)]) == 0
    out = capsys.readouterr().out
    assert "bytes of flash verified" in out and f"check: firmware {project_version()} answers STATUS" in out
    assert yun.rig.flash_info()["image"] == "sketch.hex"
    assert main(["flash", *login(yun, tmp_path), "--hex", str(variant_hex)]) == 0
    assert f"check: firmware {VARIANT} answers STATUS" in capsys.readouterr().out
    assert fw(yun) == VARIANT
    assert yun.rig.flash_read(0, load_hex(variant_hex).end) == load_hex(variant_hex).flat()


def test_oversized_and_corrupt_images_are_refused_and_the_old_firmware_answers(yun, tmp_path):
    running = fw(yun)
    crc = yun.rig.flash_info()["crc32"]
    good = PROJECT_HEX.read_text().splitlines()
    flipped = good[10][:9] + ("1" if good[10][9] == "0" else "0") + good[10][10:]     # a data digit: bad checksum
    bad = {"big.hex": to_hex([(0, bytes(APP_SECTION_BYTES + 128))]),
           "corrupt.hex": "\n".join(good[:10] + [flipped] + good[11:]) + "\n"}
    yun_side = remote(yun, tmp_path)
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
        yun_side.copy(tmp_path / name, f"/tmp/{name}")
        done = yun_side.run(f"kill-bridge && run-avrdude /tmp/{name}", check=False)
        assert done.returncode == 1 and "image refused; the flash is unchanged" in done.stderr, done.stderr
        assert yun.rig.flash_info()["crc32"] == crc
        yun.wait_ready(30)
        assert fw(yun) == running


def test_avrdude_over_the_usb_pty_writes_and_verifies(yun, tmp_path, variant_hex, capsys):
    import serial
    port = yun.usb_port.path
    serial.Serial(port, 1200).close()                # the 1200-baud touch
    done = subprocess.run(["avrdude", "-p", "atmega32u4", "-c", "avr109", "-P", port, "-b", "57600",
                           "-U", f"flash:w:{PROJECT_HEX}:i"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "bytes of flash verified" in done.stderr and "0x1e9587" in done.stderr
    assert yun.usb_port.sessions[-1][1] == "exit"
    assert yun.rig.flash_read(0, load_hex(PROJECT_HEX).end) == load_hex(PROJECT_HEX).flat()
    yun.wait_ready(30)
    assert fw(yun) == project_version()
    # crawler flash --port: the touch, avrdude, then the new firmware's STATUS
    assert main(["flash", "--port", port, "--hex", str(variant_hex), "--rest-url", yun.url]) == 0
    assert f"check: firmware {VARIANT} answers STATUS" in capsys.readouterr().out
    # PlatformIO's upload (make flash): its own touch, its wait for the bootloader's port, avrdude
    env = dict(os.environ, PLATFORMIO_CORE_DIR=str(ROOT / ".platformio"))
    done = subprocess.run([str(ROOT / ".venv" / "bin" / "pio"), "run", "-e", "yun_debian", "-t", "upload",
                           "--upload-port", port], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-1500:] + done.stderr[-1500:]
    assert "bytes of flash verified" in done.stdout + done.stderr
    yun.wait_ready(30)
    assert fw(yun) == project_version()


def test_data_put_then_get_and_the_mailbox(yun):
    auth = ("root", "arduino")
    r = requests.get(f"{yun.url}/data/put/heading/90", auth=auth, timeout=30)
    assert r.status_code == 200 and r.json() == {"response": "put", "key": "heading", "value": "90"}
    assert requests.get(f"{yun.url}/data/get/heading", auth=auth, timeout=30).json()["value"] == "90"
    assert requests.get(f"{yun.url}/data/get/heading", timeout=30).status_code == 401
    r = requests.get(f"{yun.url}/mailbox/hello", auth=auth, timeout=30)
    assert r.status_code == 200 and r.content == b""


def test_crawler_twin_with_ssh_and_usb_prints_both_and_stops_clean(tmp_path):
    with twin_process("--ssh-port", "0", "--usb") as proc:
        lines = [proc.stdout.readline() for _ in range(3)]
        assert lines[0].startswith("REST http://127.0.0.1:"), (lines, proc.stderr.read() if not lines[0] else "")
        ssh, usb = lines[1].split(), lines[2].split()
        assert ssh[:3] == ["SSH", "ssh", "-p"] and ssh[4] == "root@127.0.0.1" and "password arduino;" in lines[1]
        assert usb[0] == "USB" and os.path.exists(usb[1])
        twin_dir = str(Path(ssh[-1].rstrip(")")).parent) + "/"         # the sandbox lies in the twin's folder
        assert subprocess.run(["pgrep", "-f", twin_dir], capture_output=True).returncode == 0, "no sshd running"
        done = Remote("127.0.0.1", int(ssh[3]), "arduino", known_hosts=str(tmp_path / "kh")).run(
            "uci get arduino.@arduino[0].secure_rest_api")
        assert done.stdout == "true\n"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0
        assert subprocess.run(["pgrep", "-f", twin_dir], capture_output=True).returncode == 1, "sshd left behind"
