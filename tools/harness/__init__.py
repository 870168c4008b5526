"""The runtime harness: bus links, faults, node processes, the closed loop, the hub, logger and launcher."""
