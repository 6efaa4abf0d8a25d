"""The alarm engine: region, distance, rate and damping-floor rules on poles; ISA-18.2 lifecycle.

Pure logic: :mod:`service.alarms.rules` (observation -> level, debounce), :mod:`service.alarms.lifecycle`
(``transition(status, event, now)``), :mod:`service.alarms.classes` (Mahalanobis, nearest class, GMM).
Persistence: :mod:`service.alarms.store` (rules CRUD, operator actions, events), :func:`evaluate`.
"""
from service.alarms.engine import evaluate
from service.alarms.store import (
    acknowledge,
    active_alarms,
    create_rule,
    delete_class,
    delete_rule,
    expire_shelves,
    get_alarm,
    get_rule,
    learn_from_store,
    list_alarms,
    list_classes,
    list_events,
    list_rules,
    save_classes,
    set_in_service,
    shelve,
    unshelve,
    update_rule,
)

__all__ = [
    "acknowledge", "active_alarms", "create_rule", "delete_class", "delete_rule", "evaluate", "expire_shelves",
    "get_alarm", "get_rule", "learn_from_store", "list_alarms", "list_classes", "list_events", "list_rules",
    "save_classes", "set_in_service", "shelve", "unshelve", "update_rule",
]
