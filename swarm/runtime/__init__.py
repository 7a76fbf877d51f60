"""How a swarm is run: as processes (the supervisor, its process table and launch, run folders, chaos, joining from another host, the router process) or in one loop (the in-process evaluator)."""
