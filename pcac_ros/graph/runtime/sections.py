"""The recorder's view of the run's scenario: the nodes' section messages on ``pcac/scenario``.

Each pcac_ros node publishes the parameters it owns (:func:`pcac_ros.core.record.section_message`);
the union, the shared ones from the plant's, is the bag's scenario record. The run's scenario
is known once the plant's section is in; it names the other sections to expect.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pcac_ros.core import record, scenario
from pcac_ros.core.registry import controller_kind
from pcac_ros.graph.runtime.stats import PLANT_NODE


class ScenarioSections:
    """The section messages received, by section.

    Parameters
    ----------
    warn : callable
        Where to say that a message is not a section or that the nodes disagree.
    """

    def __init__(self, warn: Callable[[str], None]):
        self.warn = warn
        self.by_section: dict[str, dict[str, Any]] = {}
        #: the validated union once the plant's section is in (None before, or if invalid)
        self.scenario: dict[str, Any] | None = None
        self._texts: set[str] = set()
        self._recorded: list[str] = []           # the sections of the last record made

    def add(self, text: str) -> bool:
        """Take one message; True if it is a new section message."""
        if text in self._texts:                  # a latched message again
            return False
        self._texts.add(text)
        message = record.parse_section_message(text)
        if message is None:
            self.warn("ignoring a message that is not a pcac_ros scenario section")
            return False
        self.by_section[message["section"]] = message
        if PLANT_NODE in self.by_section:
            union = record.union_sections(self.by_section)
            for name, values in union["conflicts"].items():
                self.warn(f"the nodes disagree on {name}: {values} (started with different "
                          "parameters?); the bag keeps the plant's")
            try:
                self.scenario = record.decode_values(union["parameters"])
            except scenario.ScenarioError as exc:
                self.warn(f"the scenario of the sections does not validate ({exc}); stored "
                          "as sent")
                self.scenario = None
        return True

    def expected(self) -> list[str]:
        """The sections that make the run's scenario: the plant's, the disturbance's and the
        scenario's controller node's (none for open loop or your own controller)."""
        sections = [PLANT_NODE, scenario.DIST]
        if self.scenario is not None:
            executable = controller_kind(self.scenario).executable
            if executable:
                sections.append(executable)
        return sections

    def missing(self) -> list[str]:
        return [s for s in self.expected() if s not in self.by_section]

    def complete(self) -> bool:
        return self.scenario is not None and not self.missing()

    def new_record(self, **own: Any) -> dict[str, str] | None:
        """The ``pcac_ros.scenario`` record with the recorder's ``own`` parameters, if the
        sections changed since the last one made (None: no change, or no plant section)."""
        if PLANT_NODE not in self.by_section:
            return None
        union = record.union_sections(self.by_section)
        if sorted(union["sections"]) == sorted(self._recorded):
            return None
        self._recorded = list(union["sections"])
        return record.encode_record(dict(union["parameters"], **own),
                                    sections=union["sections"], conflicts=union["conflicts"])

    @property
    def recorded(self) -> list[str]:
        """The sections of the last record made."""
        return list(self._recorded)
