"""The columns of a CSV table taken from its rows, so that nothing a row records is dropped."""

from __future__ import annotations

from typing import Iterable, Sequence


def columns_of(rows: Iterable[dict], known: Sequence[str] = ()) -> list[str]:
    """The header of a table of ``rows``.

    Parameters
    ----------
    rows : iterable of dict
        The table's rows; a row may lack a column (``csv.DictWriter`` writes it empty).
    known : sequence of str
        The documented columns, in their documented order.

    Returns
    -------
    list of str
        The ``known`` columns that some row carries, in ``known``'s order, then every other key
        of the rows in first-seen order: a key added to the rows reaches the file without a
        second list to keep in step, and the documented columns keep their places. No rows:
        the ``known`` columns (a table with no runs still says what it would hold).
    """
    seen = dict.fromkeys(key for row in rows for key in row)
    if not seen:
        return list(known)
    return [c for c in known if c in seen] + [k for k in seen if k not in set(known)]
