"""The bus's access-control policy, derived from bus/registry.py: who may command the twin, start trials,
publish evidence and reinforcement. A router with credentials (bus/credentials.py) enforces it on the
identities that log in to it (zenoh `access_control`, default deny).

Ingress (what a process may send into its router), per identity S:
    put, delete, declare_queryable, reply   on mf/*/S/**      keys are named by their publisher (bus/keys.py),
                                                              so only tracking publishes tracking/evidence and
                                                              only planner planner/reinforcement
    liveliness_token                        on mf/*/health/S/** (bus/health.py: S/<pid>/<zenoh id>)
    query                                   on the queryables whose registry `users` name S: only trial
                                            stages, resets, plays and executes on the twin and starts trials;
                                            only tracking asks the twin to calibrate
    declare_subscriber, liveliness queries  on mf/**          reading is not restricted
Egress (what a router delivers) is allowed on mf/**: a message that got in was allowed by its sender's
rules. Routers (identities "router*", by login or by certificate) may do everything: each router checks
its own clients. Identities
that are no service (e.g. "observer", for `topic` and the launcher's health) can only read. Tools that run
the protocol (`experiment`, `demo`) log in as "trial".
"""

from __future__ import annotations

from collections.abc import Iterable

from bus.credentials import is_router
from bus.keys import Keys
from bus.registry import QUERYABLE, TOPICS

_CELL = "CELLPLACEHOLDER"
EVERYTHING = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
              "declare_liveliness_subscriber", "liveliness_query")
READ = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
OWN = ("put", "delete", "declare_queryable", "reply")


def _any_cell(expr: str) -> str:
    return expr.replace(f"/{_CELL}/", "/*/", 1)


def queryables_used_by(identity: str) -> list[str]:
    """Key expressions (any cell) of the queryables `identity` may ask, from the registry's `users`."""
    keys = Keys(_CELL)
    return sorted({_any_cell(t.expr(keys)) for t in TOPICS if t.kind == QUERYABLE and identity in t.users})


def policy(identities: Iterable[str]) -> dict:
    """zenoh 1.10 `access_control` for a router whose login dictionary holds `identities`."""
    names = sorted(set(identities))
    routers = [n for n in names if is_router(n)]
    rules = [
        {"id": "deliver", "permission": "allow", "flows": ["egress"], "messages": list(EVERYTHING),
         "key_exprs": ["mf/**"]},
        {"id": "read", "permission": "allow", "flows": ["ingress"], "messages": list(READ), "key_exprs": ["mf/**"]},
        {"id": "route", "permission": "allow", "flows": ["ingress", "egress"], "messages": list(EVERYTHING),
         "key_exprs": ["**"]},
    ]
    subjects = [{"id": "everyone", "usernames": names}]
    policies = [{"id": "everyone", "rules": ["deliver", "read"], "subjects": ["everyone"]}]
    if routers:
        # a router knows the routers that log in to it by their login, and those it connects to by the
        # certificate they show (mutual TLS): the router it dialled does not log in to it
        subjects.append({"id": "routers", "usernames": routers})
        subjects.append({"id": "router certificates", "cert_common_names": routers})
        policies.append({"id": "routers", "rules": ["route"], "subjects": ["routers", "router certificates"]})
    for name in names:
        if is_router(name):
            continue
        own = [f"mf/*/{name}/**"]
        mine = [{"id": f"own {name}", "permission": "allow", "flows": ["ingress"], "messages": list(OWN),
                 "key_exprs": own},
                {"id": f"alive {name}", "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
                 "key_exprs": [f"mf/*/health/{name}", f"mf/*/health/{name}/**"]}]  # token: .../<pid>/<zid>
        asks = queryables_used_by(name)
        if asks:
            mine.append({"id": f"ask {name}", "permission": "allow", "flows": ["ingress"], "messages": ["query"],
                         "key_exprs": asks})
        rules.extend(mine)
        subjects.append({"id": f"identity {name}", "usernames": [name]})
        policies.append({"id": name, "rules": [r["id"] for r in mine], "subjects": [f"identity {name}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
