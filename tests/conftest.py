"""Shared pytest fixtures.

Real datasets are read from the setting CALSVC_DATASETS (default:
``../shared/datasets`` next to the checkout); they are never copied here.
"""
from __future__ import annotations

import os
import resource
import secrets
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# the packages whose tests talk to a database: run on every backend (--db)
DB_TEST_DIRS = ("store", "worker", "service", "hardening", "followups")
DB_TEST_FILES = ("cli/test_cli_demo.py",)
# the longest files (minutes each, mostly waiting on processes), started first
LONGEST_FILES = ("hardening/test_kill.py", "cli/test_fresh_setup.py", "cli/test_install_outside_checkout.py",
                 "hardening/test_backup.py", "worker/test_kill.py")
PG_ADMIN_URL = os.environ.get("CALSVC_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--db", choices=("sqlite", "postgresql"), default=os.environ.get("CALSVC_TEST_DB", "sqlite"),
                     help="store backend of the run (scripts/test.sh runs both); with postgresql only the "
                          "tests marked db run, in a database created for this run and dropped after it")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "db: talks to the store's database (runs on both backends)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    tests_dir = Path(__file__).resolve().parent
    keep, drop = [], []
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(tests_dir).as_posix()
        if rel.split("/", 1)[0] in DB_TEST_DIRS or rel in DB_TEST_FILES:
            item.add_marker(pytest.mark.db)
        if config.getoption("--db") == "postgresql" and not item.get_closest_marker("db"):
            drop.append(item)
        else:
            keep.append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
    # the longest files first, then the files that talk to a database (mostly
    # waiting on the servers and workers they start: they overlap best with the
    # other backend's pass, run beside this one by scripts/test.sh), then the
    # in-process ones, which keep both cores busy at the end; within each group
    # files holding a slow test first (stable otherwise): under pytest-xdist
    # (CALSVC_TEST_PROCS in scripts/test.sh) a long test that starts last
    # would run alone at the end
    slow_files = {item.path for item in keep if item.get_closest_marker("slow")}

    def order(item: pytest.Item) -> tuple[int, bool, bool]:
        rel = Path(str(item.path)).resolve().relative_to(tests_dir).as_posix()
        longest = LONGEST_FILES.index(rel) if rel in LONGEST_FILES else len(LONGEST_FILES)
        return longest, item.get_closest_marker("db") is None, item.path not in slow_files

    items[:] = sorted(keep, key=order)


_FILE_SECONDS: dict[str, float] = {}
_FILE_CPU: dict[str, float] = {}
_CPU_AT_SETUP = pytest.StashKey[float]()


def _cpu_seconds() -> float:
    """User + system CPU of this process and of its reaped children (servers,
    workers, CLI calls a test started and waited for), seconds."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    item.stash[_CPU_AT_SETUP] = _cpu_seconds()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    if call.when == "teardown" and _CPU_AT_SETUP in item.stash:
        # travels to the xdist controller with the report
        outcome.get_result().user_properties.append(("cpu_s", _cpu_seconds() - item.stash[_CPU_AT_SETUP]))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # setup + call + teardown of every test, summed per file (module fixtures land on the file's first test)
    f = report.nodeid.split("::", 1)[0]
    _FILE_SECONDS[f] = _FILE_SECONDS.get(f, 0.0) + report.duration
    for k, v in report.user_properties:
        if k == "cpu_s":
            _FILE_CPU[f] = _FILE_CPU.get(f, 0.0) + float(v)


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    """The 15 files that took longest (setup + call + teardown summed; with
    xdist only the controller's view, which is the same sums), and the 15
    that cost the most CPU (the suite is CPU-bound on 2 cores: README)."""
    if not _FILE_SECONDS:
        return
    total = sum(_FILE_SECONDS.values())
    terminalreporter.write_sep("=", f"slowest files ({total:.0f} s in all)")
    for f, sec in sorted(_FILE_SECONDS.items(), key=lambda kv: -kv[1])[:15]:
        terminalreporter.write_line(f"{sec:8.1f} s {100 * sec / total:5.1f} %  {f}")
    if _FILE_CPU:
        cpu = sum(_FILE_CPU.values())
        terminalreporter.write_sep("=", f"files by CPU, test process + reaped children ({cpu:.0f} s in all)")
        for f, sec in sorted(_FILE_CPU.items(), key=lambda kv: -kv[1])[:15]:
            terminalreporter.write_line(f"{sec:8.1f} s {100 * sec / cpu:5.1f} %  {f}")


def pg_admin_connect():
    """A psycopg connection to the PostgreSQL server (pytest.fail if unreachable:
    it is part of this machine and of CI, never skipped silently)."""
    import psycopg

    try:
        return psycopg.connect(PG_ADMIN_URL, autocommit=True, connect_timeout=10)
    except psycopg.OperationalError as e:
        pytest.fail(f"PostgreSQL is not reachable at {PG_ADMIN_URL} (set CALSVC_TEST_PG): {e}", pytrace=False)


def pg_url(dbname: str) -> str:
    return PG_ADMIN_URL.rsplit("/", 1)[0] + "/" + dbname


@pytest.fixture(scope="session")
def pg_database() -> str:
    """A PostgreSQL database created for this test run (dropped at its end); its URL."""
    name = f"calsvc_test_{os.getpid()}_{secrets.token_hex(3)}"
    with pg_admin_connect() as c:
        c.execute(f"CREATE DATABASE {name}")
    yield pg_url(name)
    from store.db import close_pools

    close_pools()
    with pg_admin_connect() as c:
        c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture(scope="session", autouse=True)
def store_backend(request: pytest.FixtureRequest) -> str:
    """The run's backend. On postgresql, CALSVC_DATABASE_URL points every data
    dir (tests' processes and the servers they start) to its own schema of the
    run's database, so tests never see each other's rows."""
    backend = request.config.getoption("--db")
    if backend == "postgresql":
        url = request.getfixturevalue("pg_database")
        os.environ["CALSVC_DATABASE_URL"] = url + "?schema={data_dir}"
    else:
        os.environ.pop("CALSVC_DATABASE_URL", None)
    return backend


@pytest.fixture(autouse=True)
def _close_idle_pg_pools(store_backend: str):
    """After each test on PostgreSQL, close the test process's idle pools:
    one per data dir, each holding a connection, would add up over a run."""
    yield
    if store_backend == "postgresql":
        from store.db import close_idle_pools

        close_idle_pools()


def datasets_root() -> Path:
    return Path(os.environ.get("CALSVC_DATASETS", REPO.parent / "shared" / "datasets")).resolve()


@pytest.fixture(scope="session")
def datasets() -> Path:
    root = datasets_root()
    if not root.is_dir():
        pytest.fail(f"datasets not found at {root} (set CALSVC_DATASETS)")
    return root


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    """Where tests keep artifacts a person may want to look at (screenshots)."""
    d = Path(os.environ.get("CALSVC_ARTIFACTS", REPO / "artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d
