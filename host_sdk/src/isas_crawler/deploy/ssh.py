"""Running commands on the Yún over SSH with the system's OpenSSH client (and Debian's sshpass for passwords).

A fresh Yún has no keys, only root's password: with `password` given, ssh runs under `sshpass -e` (the password
travels in the SSHPASS variable, never on a command line) with key login turned off; without it, ssh uses the
user's keys in BatchMode. Copies use `scp -O` (the scp protocol): the Yún's dropbear has no SFTP server.
Every failure becomes a typed DeployError whose text says what went wrong and what to try.
"""
from __future__ import annotations

import os
import shlex
import shutil
import socket
import subprocess
from dataclasses import dataclass, field


class DeployError(RuntimeError):
    """Provisioning or flashing failed; `exit_code` is what the CLI exits with, `meaning` what `--help` says of it
    (exit_statuses() lists them all)."""
    exit_code, meaning = 1, "a local step failed (the build, a missing tool, the USB port)"


class Unreachable(DeployError):
    exit_code, meaning = 3, "the Yún is unreachable"


class LoginFailed(DeployError):
    """ssh refused the password or the keys."""
    exit_code, meaning = 4, "login refused"


class NotAYun(DeployError):
    """The host lacks the Yún's stock tools (uci, run-avrdude, ...)."""
    exit_code, meaning = 5, "not a Yún"


class RemoteFailed(DeployError):
    exit_code, meaning = 6, "a step on the Yún failed (provision reverts its settings)"


class NotVerified(DeployError):
    """The check after the change: REST does not answer as set, or the new firmware does not answer STATUS."""
    exit_code, meaning = 7, "the result did not check out"


def exit_statuses() -> str:
    """The exit statuses of `crawler provision` and `crawler flash`, for their --help."""
    errors = [DeployError, *DeployError.__subclasses__()]
    return "exit status: 0 done; " + "; ".join(f"{e.exit_code} {e.meaning}" for e in errors) + "; 2 bad arguments or an image refused (nothing was copied)"


@dataclass
class Remote:
    """root@host:port, logged in with `password` (None: keys), checking host keys against `known_hosts`."""
    host: str
    port: int = 22
    password: str | None = None
    user: str = "root"
    known_hosts: str | None = None
    connect_timeout: float = 10.0
    log: list = field(default_factory=list)     # the argument lists run, in order (tests and --verbose read it)

    # --- the command lines
    def options(self):
        opts = ["-o", f"ConnectTimeout={int(self.connect_timeout)}", "-o", "StrictHostKeyChecking=accept-new",
                "-o", "ServerAliveInterval=5", "-o", "ServerAliveCountMax=3", "-o", "LogLevel=ERROR"]
        if self.known_hosts:
            opts += ["-o", f"UserKnownHostsFile={self.known_hosts}"]
        if self.password is not None:
            opts += ["-o", "PubkeyAuthentication=no", "-o", "PreferredAuthentications=password",
                     "-o", "NumberOfPasswordPrompts=1"]
        else:
            opts += ["-o", "BatchMode=yes"]
        return opts

    def _prefix(self):
        return ["sshpass", "-e"] if self.password is not None else []

    def ssh_command(self, command: str) -> list[str]:
        return [*self._prefix(), "ssh", "-p", str(self.port), *self.options(), f"{self.user}@{self.host}", command]

    def scp_command(self, local, remote_path: str) -> list[str]:
        return [*self._prefix(), "scp", "-O", "-P", str(self.port), *self.options(), str(local),
                f"{self.user}@{self.host}:{remote_path}"]

    # --- running them
    def check_reachable(self):
        """Unreachable unless something accepts TCP on host:port within the connect timeout."""
        try:
            with socket.create_connection((self.host, self.port), timeout=self.connect_timeout):
                return
        except socket.gaierror as exc:
            raise Unreachable(f"{self.host}: no such host ({exc.strerror}); is the name right, or try its IP "
                              f"address (the Yún's own page lists it)") from exc
        except OSError as exc:
            raise Unreachable(f"{self.host}:{self.port} unreachable ({exc.strerror or exc}); is the Yún on and on "
                              f"this network, and is SSH on port {self.port}?") from exc

    def run(self, command: str, timeout: float = 60.0, check=True) -> subprocess.CompletedProcess:
        """Run a shell command line on the Yún; its CompletedProcess (text), or a DeployError."""
        return self._call(self.ssh_command(command), timeout, check, what=command)

    def copy(self, local, remote_path: str, timeout: float = 60.0):
        self._call(self.scp_command(local, remote_path), timeout, True, what=f"copy to {remote_path}")

    def _call(self, argv, timeout, check, what):
        for tool in {argv[0], argv[2] if argv[0] == "sshpass" else argv[0]}:
            if shutil.which(tool) is None:
                package = "sshpass" if tool == "sshpass" else "openssh-client"
                raise DeployError(f"{tool} not found; install Debian's {package} (tools/bootstrap does)")
        env = dict(os.environ)
        if self.password is not None:
            env["SSHPASS"] = self.password
        self.log.append(argv)
        try:
            done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout,
                                  stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise RemoteFailed(f"{what!r} on {self.host} did not finish within {timeout:.0f} s") from None
        login = self._login_problem(done)
        if login is not None:
            raise login
        if check and done.returncode != 0:
            detail = (done.stderr.strip() or done.stdout.strip())[-600:]
            raise RemoteFailed(f"{what!r} failed on {self.host} (exit {done.returncode}): {detail}")
        return done

    def _login_problem(self, done):
        """The DeployError for a failure to log in (not one of the remote command's), or None."""
        err = done.stderr
        code = done.returncode
        if self.password is not None and code == 5 or "Permission denied" in err:
            how = "the password" if self.password is not None else "your SSH keys (or give --password)"
            return LoginFailed(f"root@{self.host}: login refused; check {how}")
        if self.password is not None and code in (6, 7) or "HOST IDENTIFICATION HAS CHANGED" in err:
            return LoginFailed(f"{self.host}: its host key differs from the one known (a reflashed Yún, or another "
                               f"machine at that address); if expected: ssh-keygen -R '[{self.host}]:{self.port}'")
        if code == 255 and ("Connection refused" in err or "timed out" in err or "No route" in err
                            or "Could not resolve" in err):
            return Unreachable(f"{self.host}:{self.port}: {err.strip().splitlines()[-1]}")
        return None


def render(commands) -> str:
    """Argument lists as shell lines (what --dry-run prints)."""
    return "\n".join(shlex.join(c) for c in commands)
