"""``opened_session`` closes a session that another thread is still querying: zenoh's own
``with`` block raises ``RuntimeError: Already borrowed`` there, and the agent aborted."""

from __future__ import annotations

import json
import threading

import zenoh

from swarm_agent.transport import opened_session, use_small_runtime

QUERY_THREADS = 3


def _loopback(port: int) -> zenoh.Config:
    use_small_runtime()
    conf = zenoh.Config()
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class Queries:
    """Threads that query a session until told to stop, keeping any unexpected error."""

    def __init__(self, session: zenoh.Session, namespace: str) -> None:
        self.session = session
        self.namespace = namespace
        self.stop = threading.Event()
        self.started = threading.Barrier(QUERY_THREADS + 1)
        self.failures: list[BaseException] = []
        self.threads = [threading.Thread(target=self._query) for _ in range(QUERY_THREADS)]
        for thread in self.threads:
            thread.start()
        self.started.wait()  # every thread is about to query

    def _query(self) -> None:
        self.started.wait()
        while not self.stop.is_set():
            try:
                self.session.get(f"swarm/{self.namespace}/history/**", _ignore, timeout=0.01)
                self.session.liveliness().get(f"swarm/{self.namespace}/*/alive", timeout=0.01)
            except zenoh.ZError:
                return  # closed under it: what a query of a closing session meets
            except BaseException as error:
                self.failures.append(error)
                return

    def join(self) -> None:
        self.stop.set()
        for thread in self.threads:
            thread.join(timeout=5.0)


def _ignore(_reply: zenoh.Reply) -> None:
    pass


def test_a_session_closes_while_other_threads_query_it(namespace: str, port: int) -> None:
    for _ in range(10):
        with opened_session(_loopback(port)) as session:
            queries = Queries(session, namespace)
        queries.join()
        assert session.is_closed()
        assert not queries.failures, queries.failures
