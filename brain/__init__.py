"""The brain: hand-space, generalized cognitive maps, strategies and semantics.

It talks to the Avatar only over the network (see ``brain.client``); it never imports ``server``.
"""
