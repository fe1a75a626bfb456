"""The tabular cycle family of Levine, Stone and Zhang (2024): hidden states on cycles
(``constructions``: periodic, single prime, double prime) seen with a noise bit
(``env``: TabularCyclesEnv)."""
