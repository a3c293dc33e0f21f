"""The workflow executive: one sentence in, a finished experiment out (the paper's Algorithm 1).

The core (``workflow.Workflow``) talks to the other services through the ports in ``ports``; the
service shell binds them to bus calls, and the tests bind them to fakes.
"""
