"""Every transition of the search (mjvault.optimize.phases.next_phase), as a table.

The job has 2 starts and 2 further seeds (restarts), so a further seed may still be
tried while fewer than 4 seeds have been screened.
"""

import pytest

from mjvault.optimize.job import Settings
from mjvault.optimize.phases import Ended, Phase, RunChoice, Transition, next_phase

SETTINGS = Settings(starts=2, restarts=2)
SEED, SCREEN, CMAES, SLSQP, DIRECT, FREE, PULL, DONE = Phase
NEW, CURRENT, EXTENDED, BEST, RELAXED, FAILED = (
    RunChoice.NEW, RunChoice.CURRENT, RunChoice.EXTENDED, RunChoice.BEST_SCREEN,
    RunChoice.RELAXED, RunChoice.FAILED)

# (what has ended, what comes next)
TABLE = {
    "seed found, its screen follows": (
        Ended(SEED), Transition(SCREEN, NEW)),
    # The first `starts` screens.
    "screen: the next start": (
        Ended(SCREEN, starts_done=1), Transition(SEED, NEW)),
    "screen: the next start, even if this one lost its vault": (
        Ended(SCREEN, starts_done=1, lost=True, best_lost=True), Transition(SEED, NEW)),
    "last screen: the best continues": (
        Ended(SCREEN, starts_done=2), Transition(CMAES, BEST)),
    "last screen: the best continues though this one lost": (
        Ended(SCREEN, starts_done=2, lost=True), Transition(CMAES, BEST)),
    "last screen: the best lost its vault, searched again relaxed": (
        Ended(SCREEN, starts_done=2, best_lost=True), Transition(CMAES, RELAXED)),
    "last screen found a feasible vault: the best continues": (
        Ended(SCREEN, starts_done=2, feasible=True), Transition(CMAES, BEST)),
    # A further seed's screen (an earlier run failed).
    "further screen kept its vault: it continues": (
        Ended(SCREEN, starts_done=3, restarting=True), Transition(CMAES, CURRENT)),
    "further screen kept its vault, none left: it continues": (
        Ended(SCREEN, starts_done=4, restarting=True, best_lost=True),
        Transition(CMAES, CURRENT)),
    "further screen lost: the next further seed": (
        Ended(SCREEN, starts_done=3, restarting=True, lost=True), Transition(SEED, NEW)),
    "further screen lost, none left: the first failed run is polished": (
        Ended(SCREEN, starts_done=4, restarting=True, lost=True), Transition(SLSQP, FAILED)),
    # The continued open-loop run.
    "cmaes found a feasible vault: polish": (
        Ended(CMAES, starts_done=2, feasible=True), Transition(SLSQP, CURRENT)),
    "a further seed's cmaes found one: polish it": (
        Ended(CMAES, starts_done=4, feasible=True, extended=True, restarting=True),
        Transition(SLSQP, CURRENT)),
    "cmaes found none: once more, `evaluations` longer": (
        Ended(CMAES, starts_done=2), Transition(CMAES, EXTENDED)),
    "a further seed's cmaes found none: once more too": (
        Ended(CMAES, starts_done=3, restarting=True), Transition(CMAES, EXTENDED)),
    "still none: remembered as failed, a further seed": (
        Ended(CMAES, starts_done=2, extended=True),
        Transition(SEED, NEW, remember_failed=True)),
    "still none, no further seeds allowed: remembered and polished": (
        Ended(CMAES, starts_done=4, extended=True),
        Transition(SLSQP, FAILED, remember_failed=True)),
    "a further seed's run failed too: the next one, the first failure kept": (
        Ended(CMAES, starts_done=3, extended=True, restarting=True), Transition(SEED, NEW)),
    "the last further seed failed too: the first failed run is polished": (
        Ended(CMAES, starts_done=4, extended=True, restarting=True),
        Transition(SLSQP, FAILED)),
    "polished: done": (
        Ended(SLSQP, starts_done=2, feasible=True), Transition(DONE, CURRENT)),
    "polished without a feasible vault: done": (
        Ended(SLSQP, starts_done=4, restarting=True), Transition(DONE, CURRENT)),
}


# With method = "direct" the polish is followed by the direct solves.
DIRECT_SETTINGS = Settings(starts=2, restarts=2, method="direct")
DIRECT_TABLE = {
    "direct method, polished: the direct solves": (
        Ended(SLSQP, starts_done=2, feasible=True), Transition(DIRECT, CURRENT)),
    "direct method, polished without a feasible vault: the direct solves all the same": (
        Ended(SLSQP, starts_done=4, restarting=True), Transition(DIRECT, CURRENT)),
    "direct solves: done": (
        Ended(DIRECT, starts_done=2, feasible=True), Transition(DONE, CURRENT)),
    "the direct method changes nothing before the polish": (
        Ended(CMAES, starts_done=2, feasible=True), Transition(SLSQP, CURRENT)),
}


# With controls = "free" the direct solves are followed by the free solve.
FREE_SETTINGS = Settings(starts=2, restarts=2, method="direct", direct_derivatives="exact",
                         controls="free")
FREE_TABLE = {
    "free controls: the direct solves, then the free solve": (
        Ended(DIRECT, starts_done=2, feasible=True), Transition(FREE, CURRENT)),
    "free solve: done": (
        Ended(FREE, starts_done=2, feasible=True), Transition(DONE, CURRENT)),
}


# With pull = true the free solve runs for poly6 results too, and the pull follows it.
PULL_SETTINGS = Settings(starts=2, restarts=2, method="direct", direct_derivatives="exact",
                         pull=True)
PULL_TABLE = {
    "pull: the direct solves, then the free solve, poly6 controls all the same": (
        Ended(DIRECT, starts_done=2, feasible=True), Transition(FREE, CURRENT)),
    "pull: the free solve, then the pull": (
        Ended(FREE, starts_done=2, feasible=True), Transition(PULL, CURRENT)),
    "pull: done": (
        Ended(PULL, starts_done=2, feasible=True), Transition(DONE, CURRENT)),
}


# Each table with the settings its transitions hold under.
TABLES = ((SETTINGS, TABLE), (DIRECT_SETTINGS, DIRECT_TABLE), (FREE_SETTINGS, FREE_TABLE),
          (PULL_SETTINGS, PULL_TABLE))
CASES = [(settings, ended, expected, name) for settings, table in TABLES
         for name, (ended, expected) in table.items()]


@pytest.mark.parametrize("settings, ended, expected", [c[:3] for c in CASES],
                         ids=[c[3] for c in CASES])
def test_transition(settings, ended, expected):
    assert next_phase(ended, settings) == expected


def test_the_table_reaches_every_phase_and_every_run():
    outcomes = [expected for _, _, expected, _ in CASES]
    assert {t.phase for t in outcomes} == set(Phase)
    assert {t.run for t in outcomes} == set(RunChoice)
    assert {ended.phase for _, ended, _, _ in CASES} == set(Phase) - {DONE}


def test_nothing_follows_done():
    with pytest.raises(ValueError, match="no phase follows"):
        next_phase(Ended(DONE), SETTINGS)


def test_without_further_seeds_a_failed_run_is_polished_at_once():
    settings = Settings(starts=2, restarts=0)
    assert next_phase(Ended(CMAES, starts_done=2, extended=True), settings) == \
        Transition(SLSQP, FAILED, remember_failed=True)


def walk(settings, screen_lost, feasible_after):
    """The phases of a whole search: screen_lost(k) says whether the k-th screen (1-based)
    loses its vault; feasible_after(k) whether the open-loop run of the k-th seed finds
    a feasible vault. Returns [(phase, run choice)] up to DONE."""
    ended = Ended(SEED)
    path, starts_done, restarting, feasible = [], 0, False, False
    screens = []
    while True:
        t = next_phase(ended, settings)
        path.append((t.phase, t.run))
        restarting |= t.remember_failed
        if t.phase is DONE:
            return path
        if t.phase is SCREEN:
            starts_done += 1
            screens.append(screen_lost(starts_done))
        if t.phase is CMAES and t.run is not EXTENDED:
            feasible = feasible_after(starts_done)
        ended = Ended(t.phase, starts_done=starts_done, feasible=feasible,
                      lost=bool(screens) and screens[-1],
                      best_lost=all(screens[:settings.starts]),
                      extended=t.run is EXTENDED, restarting=restarting)


def test_a_search_that_never_finds_a_vault_tries_every_seed_then_polishes_the_first():
    path = walk(Settings(starts=1, restarts=2), screen_lost=lambda k: True,
                feasible_after=lambda k: False)
    assert path == [
        (SCREEN, NEW), (CMAES, RELAXED), (CMAES, EXTENDED),  # the first seed, relaxed
        (SEED, NEW), (SCREEN, NEW),  # the second: its screen lost too
        (SEED, NEW), (SCREEN, NEW),  # the third
        (SLSQP, FAILED), (DONE, CURRENT)]


def test_a_further_seed_that_keeps_its_vault_is_continued_and_polished():
    path = walk(Settings(starts=1, restarts=2), screen_lost=lambda k: k == 1,
                feasible_after=lambda k: k == 2)
    assert path == [
        (SCREEN, NEW), (CMAES, RELAXED), (CMAES, EXTENDED),
        (SEED, NEW), (SCREEN, NEW), (CMAES, CURRENT),  # kept: it continues, and finds one
        (SLSQP, CURRENT), (DONE, CURRENT)]
