"""The bench's commands (``simulate``, ``bench``): they join ``crane-gateway`` through the
entry-point group ``crane_gateway.commands`` (pyproject.toml), so the product's CLI never
imports the bench."""
