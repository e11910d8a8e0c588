"""The receding-horizon flight: one robot flown window after window along a route at scale."""
