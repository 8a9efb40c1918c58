"""The names of the files in a run directory, on the lowest floor: the deck writes some,
LAMMPS others, the run directory owns them all, and the analysis reads them."""

DECK_NAME = "in.lmp"
DATA_NAME = "data.lmp"
SCENE_JSON = "scene.json"
DUMP_NAME = "dump.lammpstrj"
LOG_NAME = "log.lammps"
#: the run's record, written last by the core run: its presence with the run's identity is
#: the "done" postcondition of the LAMMPS run (selfprop.rundir)
RUN_RECORD = "run.json"
#: the analysis of a finished run, derived from its files (selfprop.analysis.summary)
SUMMARY = "summary.json"
FAILED = "FAILED"
THERMO_TABLES = ("thermo.parquet", "thermo.csv")
#: the files of the deck's ``restart K restart.a restart.b`` line (templates/deck.lmp.j2)
RESTART_FILES = ("restart.a", "restart.b")
#: the restart file a sweep step ends with (its successor starts from it)
FINAL_RESTART = "restart.end"
RESUME_DECK = "in.resume.lmp"
LOCK_NAME = ".selfprop.lock"
#: what a run writes besides its inputs (removed before a new run: left over, these would
#: be taken for the new run's, and a stale restart file would even be resumed from)
RUN_OUTPUTS = (SUMMARY, RUN_RECORD, FAILED, *THERMO_TABLES, *RESTART_FILES, FINAL_RESTART, DUMP_NAME, LOG_NAME,
               RESUME_DECK)
INPUTS = (DECK_NAME, DATA_NAME, SCENE_JSON)
#: every name selfprop writes into a run directory (and their temporary names)
SELFPROP_FILES = frozenset((*INPUTS, *RUN_OUTPUTS, LOCK_NAME))
