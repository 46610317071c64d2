"""Helpers every layer of app/ shares, below all of them: JSON-safe numbers (``finite``) and
the force colours of the view, the recordings, the figures and the console (``palette``)."""
