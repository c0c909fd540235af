"""``sim://MODEL[?fault=...]``: a transport whose far end is a simulated printer.

The model picks the simulator: ``alps-*`` (and anything not ESC/P2) is
:class:`~drivers.alps.simulator.SimulatedAlps`; ``escp2`` and ``escp2-*`` are
:class:`~drivers.escp2.simulator.SimulatedEscp2` (which never answers: reads wait out their
deadline).

Writes go to the simulator as one transfer each; reads return its replies in real time and
respect deadlines (a reply that never comes makes ``read`` raise
:class:`~drivers.transports.errors.TransportTimeout` at the deadline). A pulled cable raises
:class:`~drivers.transports.errors.Disconnected`. ``.simulator`` is the simulated printer.
"""

from __future__ import annotations

from collections.abc import Mapping

from .base import Transport
from .errors import Disconnected, ShortWrite

__all__ = ["SimTransport"]


class SimTransport(Transport):
    """Transport to a simulated printer.

    Parameters
    ----------
    simulator : SimulatedAlps, SimulatedEscp2 or None
        The printer (anything with ``host_write``, ``host_read``, ``host_drain``,
        ``connected``); a default ``alps-md5500`` when None.
    name : str
        For messages (the URI).
    """

    def __init__(self, simulator=None, *, name: str = "sim://alps-md5500", timeout_s: float = 10.0):
        if simulator is None:
            from drivers.alps.simulator import SimulatedAlps

            simulator = SimulatedAlps()
        super().__init__(name)
        self.simulator = simulator
        self.timeout_s = float(timeout_s)

    @classmethod
    def from_query(cls, model: str, query: Mapping[str, str], *, name: str,
                   timeout_s: float = 10.0, simulator=None) -> "SimTransport":
        """The simulator the URI's model and query describe; ValueError naming the URI."""
        if simulator is None:
            from drivers.escp2.simulator import is_escp2_model

            try:
                if is_escp2_model(model):
                    from drivers.escp2.simulator import SimulatedEscp2

                    simulator = SimulatedEscp2.from_query(model, query)
                else:
                    from drivers.alps.simulator import SimulatedAlps

                    simulator = SimulatedAlps.from_query(model, query)
            except ValueError as exc:
                raise ValueError(f"{name}: {exc}") from None
        return cls(simulator, name=name, timeout_s=timeout_s)

    def _gone(self, what: str) -> Disconnected:
        return Disconnected(self.name, f"device disconnected during {what} (errno 19)", errno=19)

    def _write(self, data: bytes, timeout_s: float) -> int:
        try:
            n = self.simulator.host_write(data)
        except ConnectionError:
            raise self._gone(f"a {len(data)}-byte write") from None
        if not self.simulator.connected:
            raise Disconnected(self.name, f"device disconnected during a {len(data)}-byte write "
                               f"({n} bytes went out; errno 19)", errno=19)
        if n != len(data):
            raise ShortWrite(self.name, n, len(data))
        return n

    def _read_some(self, max_n: int, timeout_s: float) -> bytes:
        try:
            return self.simulator.host_read(max_n, timeout_s)
        except ConnectionError:
            raise self._gone("a read") from None

    def _drain(self) -> bytes:
        try:
            return self.simulator.host_drain()
        except ConnectionError:
            raise self._gone("a drain") from None

    def _close(self) -> None:
        pass
