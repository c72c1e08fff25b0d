"""A Foxglove WebSocket client for the tests, on the ``websockets`` package (no SDK code).

It offers the subprotocols ``foxglove.sdk.v1`` (foxglove-sdk >= 0.x servers) and
``foxglove.websocket.v1`` (the same protocol under its first name), reads
``serverInfo``/``advertise``/``advertiseServices``/``status``, subscribes, records binary
message data per topic, advertises client channels, publishes, calls services, and
decodes protobuf messages with the schema the server advertised (a FileDescriptorSet),
as Foxglove itself does. Its asyncio loop runs in a thread; the test calls the blocking
methods from its own.
"""
from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
_MESSAGE_DATA, _TIME, _SERVICE_RESPONSE = 1, 2, 3
_CLIENT_DATA, _CLIENT_SERVICE_REQUEST = 1, 2


class FoxgloveClient:
    """Connect to ``url`` (retrying until ``timeout``) and keep what the server sends."""

    def __init__(self, url: str, timeout: float = 20.0):
        self.url = url
        self.server_info = None
        self.channels: dict[str, dict] = {}          # topic -> advertised channel
        self.services: dict[str, dict] = {}          # name -> advertised service
        self.statuses: list[dict] = []
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.responses: dict[int, bytes] = {}
        self.failures: dict[int, str] = {}            # call id -> the server's message
        self.server_time = None
        self.closed = None                            # the close reason, once closed
        self._by_id: dict[int, str] = {}
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._thread.start()
        self._ws = self._run(self._connect(timeout), timeout + 5)
        self._reader = asyncio.run_coroutine_threadsafe(self._read(), self._loop)

    # -- plumbing ----------------------------------------------------------------------
    def _run(self, coro, timeout=10.0):
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout)

    async def _connect(self, timeout):
        deadline = time.monotonic() + timeout
        while True:
            try:
                return await websockets.connect(self.url, subprotocols=SUBPROTOCOLS,
                                                max_size=None)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)

    async def _read(self):
        try:
            async for frame in self._ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                else:
                    self._on_binary(frame)
        except websockets.ConnectionClosed as exc:
            self.closed = exc
        self.closed = self.closed or 'closed'

    def _on_text(self, msg):
        op = msg.get('op')
        if op == 'serverInfo':
            self.server_info = msg
        elif op == 'advertise':
            for ch in msg['channels']:
                self.channels[ch['topic']] = ch
        elif op == 'advertiseServices':
            for s in msg['services']:
                self.services[s['name']] = s
        elif op == 'status':
            self.statuses.append(msg)
        elif op == 'serviceCallFailure':
            self.failures[msg['callId']] = msg['message']

    def _on_binary(self, frame: bytes):
        if frame[0] == _MESSAGE_DATA:
            sub, t = struct.unpack_from('<IQ', frame, 1)
            topic = self._by_id.get(sub)
            if topic is not None:
                self.messages.setdefault(topic, []).append((t, bytes(frame[13:])))
        elif frame[0] == _TIME:
            (self.server_time,) = struct.unpack_from('<Q', frame, 1)
        elif frame[0] == _SERVICE_RESPONSE:
            _, call_id, n = struct.unpack_from('<III', frame, 1)
            self.responses[call_id] = bytes(frame[13 + n:])

    # -- the test's side ---------------------------------------------------------------
    def wait(self, predicate, timeout: float = 20.0, what: str = 'condition') -> None:
        """Poll until ``predicate()`` (the reader thread fills the fields)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if self.closed is not None:
                raise ConnectionError(f'server closed the connection: {self.closed}')
            if time.monotonic() > deadline:
                raise TimeoutError(f'no {what} within {timeout:g} s')
            time.sleep(0.02)

    def send_text(self, text: str) -> None:
        self._run(self._ws.send(text))

    def send_binary(self, data: bytes) -> None:
        self._run(self._ws.send(data))

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub = len(self._by_id) + 1
            self._by_id[sub] = topic
            subs.append({'id': sub, 'channelId': self.channels[topic]['id']})
        self.send_text(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def advertise(self, channel_id: int, topic: str, schema_name: str,
                  encoding: str = 'json') -> None:
        self.send_text(json.dumps({'op': 'advertise', 'channels': [
            {'id': channel_id, 'topic': topic, 'encoding': encoding,
             'schemaName': schema_name}]}))

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.send_binary(bytes([_CLIENT_DATA]) + struct.pack('<I', channel_id) + payload)

    def request(self, name: str, payload: bytes, call_id: int) -> None:
        """Call an advertised service (JSON); the answer lands in :attr:`responses` or
        :attr:`failures` under ``call_id``."""
        service_id = self.services[name]['id']
        self.send_binary(bytes([_CLIENT_SERVICE_REQUEST])
                         + struct.pack('<III', service_id, call_id, 4) + b'json' + payload)

    def answered(self, call_id: int) -> bool:
        return call_id in self.responses or call_id in self.failures

    def decoder(self, topic: str):
        """``decode(payload)`` for a protobuf channel, from its advertised schema."""
        ch = self.channels[topic]
        assert ch['encoding'] == 'protobuf' and ch['schemaEncoding'] == 'protobuf'
        files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch['schema']))
        pool = descriptor_pool.DescriptorPool()
        for f in files.file:
            pool.Add(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch['schemaName']))
        return cls.FromString

    def close(self) -> None:
        try:
            self._run(self._ws.close(), 5)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5)
