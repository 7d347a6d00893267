"""The Avatar's control, in parts: the loop (``loop``), the motion supervisor (``motion``),
stream sessions (``streams``), the event log (``events``) and the domain exceptions
(``errors``). :class:`server.controller.Controller` is the facade the routes use."""
