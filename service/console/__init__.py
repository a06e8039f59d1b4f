"""The web console at ``/``: server-rendered HTML pages (no script or asset
from outside the service: it works on a factory network without internet),
signed in with an API key kept in a signed, expiring, HttpOnly,
SameSite=Strict cookie (service.console.session). Pages: calibrations
list -> job -> report; camera history with plots and drift maps; fleet
statistics; batches with live progress. The console shows exactly what the
key's API calls would (the same station isolation: another station's camera
is 404)."""
