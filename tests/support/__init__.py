"""What the tests share for running the service: real `calsvc serve` and
`calsvc worker` processes (:mod:`tests.support.servers`), an in-process
``TestClient(create_app(settings))`` for request-shape tests
(:mod:`tests.support.inprocess`), the HTTP helpers both use
(:mod:`tests.support.http`) and polling for what another process does
(:mod:`tests.support.polling`)."""
