"""HTTP routers of the trial server (one module per resource); see app/web/server.py."""
