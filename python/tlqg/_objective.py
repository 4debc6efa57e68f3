"""The type of :attr:`tlqg.Plan.objective`."""


class Objective(float):
    """A plan's objective ``J``: a ``float`` in every respect (value,
    arithmetic, comparisons, ``repr``, pickling) except that ``str()`` and
    ``print()`` show it to 8 significant digits, as ``tlqg plan`` reports it
    (``2.1815121`` for paper-car, whose value is 2.18151209815695...).
    ``float(j)`` or ``repr(j)`` give every digit."""

    __slots__ = ()

    def __str__(self) -> str:
        return format(float(self), ".8g")

    def __repr__(self) -> str:
        return float.__repr__(self)

    def __reduce__(self):
        return (Objective, (float(self),))
