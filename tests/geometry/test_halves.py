"""Independent items worked as two halves on two threads: the results are the sequential ones,
in order, and the second half runs on a thread of its own."""

from __future__ import annotations

import threading

from geometry.halves import each_in_halves


def test_each_in_halves_gives_the_items_in_order_the_second_half_on_another_thread():
    seen: dict[int, int] = {}

    def work(i: int) -> int:
        seen[i] = threading.get_ident()
        return i * i

    assert each_in_halves(work, 5) == [i * i for i in range(5)]
    main = threading.get_ident()
    assert [seen[i] == main for i in range(5)] == [True, True, False, False, False]
    assert each_in_halves(work, 1) == [0] and each_in_halves(work, 0) == []
