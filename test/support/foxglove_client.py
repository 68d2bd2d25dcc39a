"""A minimal Foxglove WebSocket protocol client for the tests (``websockets``, sync API)."""

import json
import struct
import time

from websockets.exceptions import ConnectionClosed

#: The protocol the foxglove-sdk server speaks.
SUBPROTOCOL = 'foxglove.sdk.v1'
#: Opcode of a binary message-data frame.
MESSAGE_DATA = 1
#: Opcode of a binary server-time frame (the server's ``time`` capability).
SERVER_TIME = 2


def open_connection(url, **options):
    """Open a websockets (sync) connection with the SDK's subprotocol."""
    from websockets.sync.client import connect
    # Entered as a context manager: websockets >= 17 deprecates the bare call.
    return connect(url, subprotocols=[SUBPROTOCOL], **options).__enter__()


class FoxgloveClient:
    """Connects, collects serverInfo and advertised channels, subscribes, decodes messages."""

    def __init__(self, url, open_timeout=10.0):
        self.ws = open_connection(url, open_timeout=open_timeout, max_size=None)
        self.server_info = None
        self.channels = {}  # topic -> advertised channel
        self.by_sub = {}  # subscription id -> topic
        self.messages = {}  # topic -> [(log_time_ns, decoded JSON)]
        self.times = []  # server times [ns], in order
        self.closed = False

    def _handle(self, frame):
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get('op') == 'serverInfo':
                self.server_info = msg
            elif msg.get('op') == 'advertise':
                for ch in msg['channels']:
                    self.channels[ch['topic']] = ch
            return
        if frame[0] == MESSAGE_DATA:
            sub, log_time = struct.unpack_from('<IQ', frame, 1)
            topic = self.by_sub[sub]
            self.messages.setdefault(topic, []).append((log_time, json.loads(frame[13:])))
        elif frame[0] == SERVER_TIME:
            self.times.append(struct.unpack_from('<Q', frame, 1)[0])

    def poll(self, seconds):
        """Handle every frame that arrives within ``seconds``."""
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            if self.closed:
                return
            try:
                self._handle(self.ws.recv(timeout=left))
            except TimeoutError:
                return
            except ConnectionClosed:  # the server stopped (the run ended)
                self.closed = True
                return

    def wait_for(self, predicate, timeout):
        """Poll until ``predicate(self)`` holds; False at the timeout."""
        deadline = time.monotonic() + timeout
        while not predicate(self):
            if time.monotonic() > deadline:
                return False
            self.poll(0.05)
        return True

    def subscribe(self, topics):
        """Subscribe to the advertised channels of ``topics``."""
        subs = []
        for k, topic in enumerate(topics, start=1 + len(self.by_sub)):
            self.by_sub[k] = topic
            subs.append({'id': k, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def close(self):
        self.ws.close()
