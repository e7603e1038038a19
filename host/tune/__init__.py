"""``auvrig tune``: tunable parameters chosen to minimise a campaign's cost on the batch
path (:mod:`.objective` the cost, :mod:`.search` the optimiser and its runs)."""
