"""nbgrader configuration for the book: every chapter folder in notebooks/ is one assignment.

The instructor versions (with solutions and hidden tests) live directly in notebooks/<NN_name>/<NN_name>.ipynb,
so the course root is this directory and the source directory is "." (nbgrader's usual layout would be
source/<assignment>/). nbgrader writes the student versions to release/<assignment>/, collected work goes to
submitted/<student>/<assignment>/ and grades to autograded/ and gradebook.db, all next to this file.
nbgrader has no "all assignments" switch for generate_assignment: `make student` loops over the chapter folders.
"""

import os

c = get_config()  # noqa: F821 - nbgrader injects get_config into its configuration files

c.CourseDirectory.root = os.path.dirname(os.path.abspath(__file__))
c.CourseDirectory.source_directory = "."
c.CourseDirectory.release_directory = "release"
c.CourseDirectory.submitted_directory = "submitted"
c.CourseDirectory.autograded_directory = "autograded"
c.CourseDirectory.feedback_directory = "feedback"
c.CourseDirectory.course_id = "handover_tutorial"

# Only the chapter notebook of each folder is an assignment notebook; scratch notebooks a student makes are not.
c.CourseDirectory.notebook_id = "[0-9][0-9]_*"

# The chapters write figures and logs next to themselves while they run; those are not part of a release.
# (.handover_tutorial.lock is the lock that chapter 8's run of the experiment holds on its folder.)
c.CourseDirectory.ignore = [".ipynb_checkpoints", "*.pyc", "__pycache__", "*.jsonl", "*.png", "trial_seed*.json",
                            "*.part", "*.running", "initial_evaluation.json", ".handover_tutorial.lock"]

# A chapter that runs simulations can take a while per cell with the real settings.
c.ExecutePreprocessor.timeout = 1800
# A graded cell gets zero points if it writes to stderr; the package's checks print only to stdout.
