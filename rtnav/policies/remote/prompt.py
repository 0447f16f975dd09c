"""Prompt builder: instruction + optional route hint in a configurable template.

The default template follows the prompt structure NaVILA was trained with (history frames,
current frame, task): one image token per history frame, one for the current frame, then the
task in quotes and the action space. The task is the instruction with the route hint, when
shown this step, appended after it (docs/method.md: the hint is appended to the instruction).

NaVILA's own server builds this prompt itself from the bare task (its `query` field), so the
NaVILA client sends `task()` by default; `prompt()` is what servers that take a whole prompt
(or vla-eval model servers, as `prompt`) receive.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

NAVILA_TEMPLATE = (
    "Imagine you are a robot programmed for navigation tasks. You have been given a video of "
    "historical observations {history}, and current observation {current}. Your assigned task "
    'is: "{task}" Analyze this series of images to decide your next action, which could be '
    "turning left or right by a specific degree, moving forward a certain distance, or stop if "
    "the task is completed."
)
"""NaVILA's published prompt structure; {history}, {current} and {task} are filled in."""

FIELDS = frozenset({"history", "current", "task", "instruction", "hint", "n_history"})


@dataclass(frozen=True)
class PromptConfig:
    """template: str.format template over FIELDS ({task} is required).
    image_token: the model's image placeholder, repeated once per frame.
    n_frames: frames the model sees per decision (history + current; docs/method.md: 8).
    hint_separator: text between the instruction and an appended hint."""

    template: str = NAVILA_TEMPLATE
    image_token: str = "<image>\n"
    n_frames: int = 8
    hint_separator: str = " "

    def __post_init__(self) -> None:
        try:
            names = {f for _, f, _, _ in string.Formatter().parse(self.template) if f is not None}
        except ValueError as err:
            raise ValueError(f"PromptConfig.template is not a format string: {err}") from None
        unknown = names - FIELDS
        if unknown:
            raise ValueError(
                f"PromptConfig.template has unknown fields {sorted(unknown)} "
                f"(known: {sorted(FIELDS)})"
            )
        if "task" not in names and "instruction" not in names:
            raise ValueError("PromptConfig.template must contain {task} or {instruction}")
        if self.n_frames < 1:
            raise ValueError(f"PromptConfig.n_frames must be >= 1, got {self.n_frames}")

    def task(self, instruction: str, hint: str | None = None) -> str:
        """The instruction, with the hint appended when one is shown."""
        if not isinstance(instruction, str):
            raise ValueError(f"instruction must be str, got {type(instruction).__name__}")
        if hint is not None and not isinstance(hint, str):
            raise ValueError(f"hint must be str or None, got {type(hint).__name__}")
        instruction = instruction.strip()
        if hint is None or not hint.strip():
            return instruction
        return f"{instruction}{self.hint_separator}{hint.strip()}"

    def prompt(self, instruction: str, hint: str | None = None) -> str:
        """The whole prompt of one decision."""
        n_history = self.n_frames - 1
        return self.template.format(
            history=self.image_token * n_history,
            current=self.image_token,
            task=self.task(instruction, hint),
            instruction=instruction.strip(),
            hint="" if hint is None else hint.strip(),
            n_history=n_history,
        )
