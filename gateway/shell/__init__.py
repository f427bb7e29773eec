"""The shell: buses, clocks, threads and files around the core (service, analyze)."""
