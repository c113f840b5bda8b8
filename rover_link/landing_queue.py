"""The landing order for several UAVs sharing one pad (paper §VI.B).

One UAV is cleared at a time. The queue advances when the cleared UAV has
landed and left the pad again (or is out of the game: failed, aborted for
good); only then is the pad free for the next. A cleared UAV that gives up
its turn (a landing timeout, an abort) goes to the back, since "the landing
does not always happen within a given time instant" (§VI.B) and the others
should not wait on it; a UAV found on the pad goes to the front, since
whoever sits on the pad holds it.
"""

from __future__ import annotations


class LandingQueue:
    def __init__(
        self,
        uav_ids: list[int],
        waiting: tuple[int, ...] | None = None,
        landed_order: tuple[int, ...] = (),
    ) -> None:
        """A fresh queue in ascending id order, or one restored (``waiting``, ``landed_order``)."""
        self._waiting: list[int] = sorted(uav_ids) if waiting is None else list(waiting)
        self.landed_order: list[int] = list(landed_order)

    @property
    def cleared(self) -> int | None:
        return self._waiting[0] if self._waiting else None

    @property
    def order(self) -> tuple[int, ...]:
        return tuple(self._waiting)

    def landed(self, uav_id: int) -> None:
        if uav_id not in self.landed_order:
            self.landed_order.append(uav_id)

    def release(self, uav_id: int) -> None:
        """``uav_id`` no longer needs the pad (left it again, or failed)."""
        if uav_id in self._waiting:
            self._waiting.remove(uav_id)

    def send_to_back(self, uav_id: int) -> None:
        """``uav_id`` gave up its turn but still wants to land: everyone else goes first."""
        if uav_id in self._waiting:
            self._waiting.remove(uav_id)
            self._waiting.append(uav_id)

    def move_to_front(self, uav_id: int) -> None:
        """``uav_id`` holds the pad now (it is on it), queued or not."""
        if uav_id in self._waiting:
            self._waiting.remove(uav_id)
        self._waiting.insert(0, uav_id)
