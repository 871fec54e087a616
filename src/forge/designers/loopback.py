"""A stand-in OpenAI-compatible chat server on loopback, for tests and benchmarks of the LLM path.

Every chat request is answered with a valid cheetah reward whose speed weight is a hash of the
request, so different prompts get different rewards and the same prompt the same one. It counts the
requests, how many were in flight at once, and when each came and went; ``delay(n)`` (n = 1 for the
first request) says how long the server thinks before answering request n, and ``failure(n)`` an
HTTP status to answer it with instead (None: answer), sent with ``Retry-After: 0`` for a 429.
``answered`` counts the successful replies per request body: a run that asks nothing twice keeps
every count at 1. No model is involved: point ``FORGE_LLM_BASE_URL`` at :attr:`LoopbackChatServer.url`
to exercise a run's LLM path (requests, retries, cache, latency) on a machine without one.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable

CODE = '''import numpy as np


def compute_reward(observation, action):
    speed_weight = {w}
    speed = speed_weight * observation[..., 8]
    effort = np.sum(np.square(action), axis=-1)
    return speed - 0.05 * effort, {{"speed": speed, "effort": effort}}
'''


class LoopbackChatServer:
    def __init__(self, delay: Callable[[int], float] = lambda n: 0.0,
                 failure: Callable[[int], int | None] = lambda n: None) -> None:
        self.chats = 0
        self.answered: dict[str, int] = {}
        self.failure = failure
        self.in_flight = 0
        self.max_in_flight = 0
        self.reply_times: list[float] = []
        self.requests: list[tuple[float, float]] = []
        """(came, went) of every request, in the order they were answered."""
        self.delay = delay
        lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def _send(self, body: dict, status: int = 200) -> None:
                data = json.dumps(body).encode()
                self.send_response(status)
                if status == 429:
                    self.send_header("Retry-After", "0")
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):
                self._send({"object": "list", "data": [{"id": "fake", "object": "model", "owned_by": "t"}]})

            def do_POST(self):
                came = time.monotonic()
                req = self.rfile.read(int(self.headers["Content-Length"]))
                with lock:
                    outer.chats += 1
                    n = outer.chats
                    outer.in_flight += 1
                    outer.max_in_flight = max(outer.max_in_flight, outer.in_flight)
                try:
                    time.sleep(outer.delay(n))
                    status = outer.failure(n)
                    if status is not None:
                        self._send({"error": {"message": "overloaded", "type": "server_error"}}, status)
                        return
                    digest = hashlib.sha256(req).hexdigest()
                    with lock:
                        outer.answered[digest] = outer.answered.get(digest, 0) + 1
                    w = 0.5 + int(hashlib.sha256(req).hexdigest()[:6], 16) / 16**6
                    text = f"Reward forward speed.\n\n```python\n{CODE.format(w=round(w, 4))}```"
                    self._send({
                        "id": "x", "object": "chat.completion", "created": 0, "model": "fake",
                        "choices": [{"index": 0, "finish_reason": "stop",
                                     "message": {"role": "assistant", "content": text}}],
                        "usage": {"prompt_tokens": 100, "completion_tokens": 50, "total_tokens": 150},
                    })
                finally:
                    with lock:
                        outer.in_flight -= 1
                        went = time.monotonic()
                        outer.reply_times.append(went)
                        outer.requests.append((came, went))

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def llm_settings(self) -> dict:
        """``llm`` settings of a run that talks to this server (no retries, no trial run)."""
        return {"base_url": self.url, "model": "fake", "api_key": "k", "max_retries": 0, "trial": False}

    def close(self) -> None:
        self.httpd.shutdown()
