"""A raw client of pkmlab's UDP protocol for the tests of the virtual target: HELLO, COMMANDs,
ESTOP, BYE, and the STATEs it gets back (no ControlLoop in between)."""

import socket
import time

from pkmlab.realtime import protocol as P


class RawClient:
    """A raw protocol client (no ControlLoop): HELLO, COMMANDs, and the STATEs it gets back."""

    def __init__(self, port, host="127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((host, port))
        self.sock.setblocking(False)
        self.seq = 0
        self.states = []  # (arrival time, message)

    def send(self, data):
        self.sock.send(data)

    def next_seq(self):
        self.seq += 1
        return self.seq

    def hello(self):
        self.send(P.encode_hello(self.next_seq(), 0, time.monotonic(), 2))

    def command(self, tau):
        data = P.encode_command(self.next_seq(), self.states[-1][1].seq if self.states else 0, time.monotonic(), tau)
        self.send(data)
        return data

    def drain(self):
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                return
            code, m = P.decode(data)
            assert code == P.OK, P.CODE_NAMES[code]
            if m.type == P.STATE:
                self.states.append((time.monotonic(), m))

    def connect(self, timeout=5.0):
        t_end = time.monotonic() + timeout
        while not self.states:
            assert time.monotonic() < t_end, "no STATE from the target"
            self.hello()
            time.sleep(0.02)
            self.drain()
        return self.states[-1][1]

    @property
    def messages(self) -> list:
        """The STATEs received, without their arrival times."""
        return [m for _, m in self.states]

    def for_s(self, seconds, send):
        """Call send() and drain every 1 ms for ``seconds``."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            send()
            time.sleep(0.001)
            self.drain()

    def close(self):
        self.send(P.encode_bye(self.next_seq(), 0, time.monotonic()))
        self.sock.close()
