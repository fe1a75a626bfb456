"""The periodic-cart family of Levine, Stone and Zhang (2024): the ring track, its
junction jumps and its picture (``ring``), and the Ex-BMDP with distractor carts
(``env``: PeriodicCart)."""
