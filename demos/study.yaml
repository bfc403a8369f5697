# The bundled simulated study (make demo): the paper's three tasks under its three
# conditions, six simulated participants drawn from the default population, two trials
# each, condition blocks counterbalanced by a balanced Latin square. docs/study.md.
format: csa.study/1
name: bundled
seed: 2021
tasks:
  - ../tasks/rivets.yaml
  - ../tasks/polishing.yaml
  - ../tasks/layup.yaml
conditions: [manual, divisible, corrective]
participants: 6
trials: 2
order: latin_square
variability: per_participant
logs: [mcap]
compare: paper_table1.csv
# the report: paired tests between the conditions (the test chosen per comparison),
# Holm-corrected, the figures as PNG and PDF
report:
  paired_tests: auto
  correction: holm
  figure_formats: [png, pdf]
