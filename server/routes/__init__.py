"""HTTP routes, one small module per resource; ``server.app`` includes their routers."""
