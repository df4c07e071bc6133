"""A twin service's background thread: `start_thread()` runs the service's `_run()` in a named daemon thread, which
loops until `_stop` is set; `stop_thread()` sets it and waits. The USB port (usb.py) and the ATmega tools' socket
(mcu.py) are built on it."""

import threading


class ServiceThread:
    """Base of a service: call `__init__(name)` first; the service defines `_run()`, which must return soon after
    `self._stop` is set."""

    def __init__(self, name):
        self._name = name
        self._stop = threading.Event()
        self._thread = None

    def start_thread(self):
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def stop_thread(self, timeout=5.0):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
