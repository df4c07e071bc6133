"""`crawler provision` and `crawler flash` without a Yún: images refused before anything is copied, the commands
they run (--dry-run), and clear errors for an unreachable host. Against the twin's real sshd: tests/hil/test_hil_dayone.py."""
import shlex
import socket
import subprocess
import sys

import pytest

from isas_crawler.cli import main
from isas_crawler.deploy import commands
from isas_crawler.deploy.image import APP_SECTION_BYTES, ImageError, load_hex, parse_hex, to_hex

GOOD = to_hex([(0, bytes(range(256)) * 4)])


def closed_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_password_hash_is_the_yun_default_for_arduino():
    # The Yún ships sha256("arduino"); openwrt/etc/config/arduino holds the same value.
    assert commands.password_hash("arduino") == "775e9f944188a7bcb36e9ca5dc51672b44bcceeb7d56d89dfb914eb3a1ff2d69"
    assert commands.password_hash("arduino") in (commands.OPENWRT / "etc" / "config" / "arduino").read_text()


def test_intel_hex_round_trip_and_what_is_refused(tmp_path):
    image = parse_hex(GOOD)
    assert image.size == 1024 and image.end == 1024 and image.flat()[:4] == b"\x00\x01\x02\x03"
    assert parse_hex(image.to_hex()).flat() == image.flat()
    lines = GOOD.splitlines()
    bad_checksum = "\n".join([lines[0][:-2] + "00", *lines[1:]])
    cases = {
        "not Intel HEX": "hello world\n",
        "checksum mismatch": bad_checksum,
        "no end-of-file record": "\n".join(lines[:-1]),
        "beyond the 28672 B application section": to_hex([(APP_SECTION_BYTES - 8, bytes(16))]),
        "non-hex characters": GOOD.replace(lines[2], lines[2][:9] + "ZZ" + lines[2][11:]),
        "data after the end-of-file record": GOOD + lines[0] + "\n",
        "record type 0x07": ":00000007F9\n:00000001FF\n",
    }
    for reason, text in cases.items():
        with pytest.raises(ImageError, match=reason):
            parse_hex(text, "x.hex")
    elf = tmp_path / "firmware.elf"
    elf.write_bytes(b"\x7fELF\x01\x01\x01\x00" + bytes(range(256)))
    with pytest.raises(ImageError, match="binary data"):
        load_hex(elf)
    with pytest.raises(ImageError, match="No such file"):
        load_hex(tmp_path / "none.hex")


def test_firmware_version_is_read_from_the_image():
    assert commands.firmware_version(b'\x00\x01{"fw":"0.1.0","up_ms":&') == "0.1.0"
    assert commands.firmware_version(bytes(100)) is None


def test_provision_dry_run_prints_scp_then_one_remote_command(capsys):
    assert main(["provision", "--host", "yun.local", "--rest", "password", "--new-password", "s3cret",
                 "--password", "arduino", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "arduino" not in out.replace("arduino.@arduino", "").replace("uci commit arduino", "").replace(
        "uci revert arduino", ""), "the login password must never be on a command line"
    scp, ssh = (shlex.split(line) for line in out.splitlines())
    assert scp[:3] == ["sshpass", "-e", "scp"] and "-O" in scp and scp[-1] == "root@yun.local:/tmp/90-isas-crawler"
    assert scp[-2].endswith("openwrt/etc/uci-defaults/90-isas-crawler")
    assert ssh[:3] == ["sshpass", "-e", "ssh"] and ssh[-2] == "root@yun.local"
    remote = ssh[-1]
    assert remote.startswith("{ sh /tmp/90-isas-crawler && ")
    assert "uci set arduino.@arduino[0].secure_rest_api=true" in remote
    assert f"uci set arduino.@arduino[0].password={commands.password_hash('s3cret')}" in remote
    assert "|| { uci revert arduino;" in remote, "a failed step must leave nothing half-applied"


def test_provision_with_keys_uses_batch_mode(capsys):
    assert main(["provision", "--host", "h", "--ssh-port", "2222", "--rest", "open", "--dry-run"]) == 0
    scp, ssh = (shlex.split(line) for line in capsys.readouterr().out.splitlines())
    assert ssh[0] == "ssh" and "BatchMode=yes" in ssh and ssh[ssh.index("-p") + 1] == "2222"
    assert "secure_rest_api=false" in ssh[-1] and "password=" not in ssh[-1]
    with pytest.raises(ValueError):
        commands.provision_script(rest="sometimes")


def test_flash_dry_runs_over_wifi_and_usb(capsys):
    assert main(["flash", "--host", "yun.local", "--password", "pw", "--dry-run"]) == 0
    build, scp, ssh = (shlex.split(line) for line in capsys.readouterr().out.splitlines())
    assert build[1:] == ["run", "-e", "yun_debian"]
    assert scp[-2].endswith(".pio/build/yun_debian/firmware.hex") and scp[-1] == "root@yun.local:/tmp/sketch.hex"
    assert ssh[-1] == "merge-sketch-with-bootloader.lua /tmp/sketch.hex && kill-bridge && run-avrdude /tmp/sketch.hex"
    assert main(["flash", "--port", "/dev/ttyACM0", "--hex", "x.hex", "--dry-run"]) == 0
    (avrdude,) = (shlex.split(line) for line in capsys.readouterr().out.splitlines())
    assert avrdude[:1] == ["avrdude"] and avrdude[avrdude.index("-c") + 1] == "avr109"
    assert "flash:w:x.hex:i" in avrdude and avrdude[avrdude.index("-P") + 1] == "/dev/ttyACM0"


def test_flash_needs_exactly_one_target(capsys):
    assert main(["flash", "--dry-run"]) == 2
    assert "--host" in capsys.readouterr().err
    result = subprocess.run([sys.executable, "-m", "isas_crawler.cli", "flash", "--host", "h", "--port", "p"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "not allowed with" in result.stderr


def test_bad_images_are_refused_before_the_host_is_contacted(tmp_path, capsys):
    # The host is unreachable: a refusal (2) rather than "unreachable" (3) proves nothing was tried on it.
    port = closed_port()
    big = tmp_path / "big.hex"
    big.write_text(to_hex([(0, bytes(APP_SECTION_BYTES + 1))]))
    corrupt = tmp_path / "corrupt.hex"
    corrupt.write_text("\n".join(GOOD.splitlines()[:-1]))
    for image, reason in ((big, "application section"), (corrupt, "end-of-file")):
        assert main(["flash", "--host", "127.0.0.1", "--ssh-port", str(port), "--hex", str(image)]) == 2
        err = capsys.readouterr().err
        assert "refused, nothing was copied" in err and reason in err


def test_unreachable_host_is_a_clear_error(tmp_path, capsys):
    port = closed_port()
    good = tmp_path / "good.hex"
    good.write_text(GOOD)
    assert main(["provision", "--host", "127.0.0.1", "--ssh-port", str(port), "--rest", "open"]) == 3
    assert f"127.0.0.1:{port} unreachable" in capsys.readouterr().err
    assert main(["flash", "--host", "127.0.0.1", "--ssh-port", str(port), "--hex", str(good)]) == 3
    assert "unreachable" in capsys.readouterr().err
    assert main(["provision", "--host", "no-such-host.invalid", "--rest", "open", "--connect-timeout", "3"]) == 3
    assert "no such host" in capsys.readouterr().err


def test_provision_and_flash_help_list_every_exit_status(capsys):
    from isas_crawler.deploy.ssh import DeployError
    for command in ("provision", "flash"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        shown = " ".join(capsys.readouterr().out.split())
        for error in (DeployError, *DeployError.__subclasses__()):
            assert f"{error.exit_code} {error.meaning}" in shown, (command, error)
    assert sorted(e.exit_code for e in DeployError.__subclasses__()) == [3, 4, 5, 6, 7]
