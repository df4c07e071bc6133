"""`crawler provision` and `crawler flash`: the commands they would run (--dry-run), and their checks."""
import shlex
import subprocess
import sys

import pytest

from isas_crawler.cli import main
from isas_crawler.deploy import commands


def test_password_hash_is_the_yun_default_for_arduino():
    # The Yún ships sha256("arduino"); openwrt/etc/config/arduino holds the same value.
    assert commands.password_hash("arduino") == "775e9f944188a7bcb36e9ca5dc51672b44bcceeb7d56d89dfb914eb3a1ff2d69"
    assert commands.password_hash("arduino") in (commands.OPENWRT / "etc" / "config" / "arduino").read_text()


def test_provision_dry_run_prints_scp_then_uci(capsys):
    assert main(["provision", "--host", "yun.local", "--rest", "password", "--password", "s3cret", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    scp, ssh = (shlex.split(line) for line in lines)
    assert scp[0] == "scp" and scp[-1] == "root@yun.local:/tmp/90-isas-crawler"
    assert scp[-2].endswith("openwrt/etc/uci-defaults/90-isas-crawler")
    assert ssh[0] == "ssh" and ssh[-2] == "root@yun.local"
    remote = ssh[-1].split(" && ")
    assert remote[0] == "sh /tmp/90-isas-crawler"
    assert "uci set arduino.@arduino[0].secure_rest_api=true" in remote
    assert f"uci set arduino.@arduino[0].password={commands.password_hash('s3cret')}" in remote
    assert remote[-2:] == ["uci commit arduino", "rm -f /tmp/90-isas-crawler"]


def test_provision_open_rest():
    (_scp, ssh) = commands.provision_commands("h", rest="open")
    assert "secure_rest_api=false" in ssh[-1] and "password=" not in ssh[-1]
    with pytest.raises(ValueError):
        commands.provision_commands("h", rest="sometimes")


def test_flash_over_usb_builds_then_uploads(capsys):
    assert main(["flash", "--port", "/dev/ttyACM0", "--dry-run"]) == 0
    build, upload = (shlex.split(line) for line in capsys.readouterr().out.splitlines())
    assert build[1:] == ["run", "-e", "yun_debian"]
    assert upload[1:] == ["run", "-e", "yun_debian", "-t", "upload", "--upload-port", "/dev/ttyACM0"]


def test_flash_over_wifi_uses_the_yuns_run_avrdude():
    build, scp, ssh = commands.flash_commands(host="yun.local")
    assert scp[-2].endswith(".pio/build/yun_debian/firmware.hex") and scp[-1] == "root@yun.local:/tmp/sketch.hex"
    assert ssh[-1] == "merge-sketch-with-bootloader.lua /tmp/sketch.hex && kill-bridge && run-avrdude /tmp/sketch.hex"


def test_flash_needs_exactly_one_target():
    with pytest.raises(ValueError):
        commands.flash_commands()
    with pytest.raises(ValueError):
        commands.flash_commands(host="h", port="/dev/x")
    result = subprocess.run([sys.executable, "-m", "isas_crawler.cli", "flash", "--dry-run"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "--host" in result.stderr


def test_provision_reports_a_missing_host_cleanly(capsys):
    # A host that cannot be reached: ssh/scp fail fast (BatchMode, ConnectTimeout) and the exit code says so.
    rc = main(["provision", "--host", "127.0.0.1", "--timeout", "20"])
    assert rc != 0
