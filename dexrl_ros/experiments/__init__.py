"""Reproductions of the thesis's chapter-3 figures on the toy system (eq 3.1).

- :mod:`.lstd_data_size` -- Fig 3.2 / 3.3: training-set size vs MSTDE and greedy-policy reward.
- :mod:`.policy_iteration` -- Fig 3.4: AC-REPS vs epsilon-greedy learning curves.
- :mod:`.commands` -- the ``dexrl experiment`` CLI group.
"""


def write_csv(rows, path, fields):
    """Write dict rows to a CSV file with the given column order."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in fields})
