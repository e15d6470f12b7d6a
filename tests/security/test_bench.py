"""``scaffold bench messaging --tls``: every case delivers, and the report puts TLS next to plain TCP."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def test_bench_messaging_tls_reports_both(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "scaffold_agents.cli", "bench", "messaging", "--json", "--tls",
                           "--count", "40", "--rate", "200", "--topology", "router"],
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    router = result["router"]
    for case in ("tcp", "tls", "tls_acl"):
        # The first poses may go out before the subscriber is known; most must arrive, none refused.
        assert router[case]["received"] >= 30 and router[case]["rejected"] == 0, (case, router[case])
        assert router[case]["p50_ms"] > 0
    assert "tls_cost_p50_ms" in router and "tls_acl_cost_p50_ms" in router
