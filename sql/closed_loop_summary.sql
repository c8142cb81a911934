-- Closed loop, per run, phase, epoch, checkpoint and subset: the physical grasp success rate of
-- the executed top-1 predictions, with its 95 % Wilson interval, beside their rectangle
-- accuracy, and how often the two verdicts disagree.
--
-- The accuracy rule (schemas/README.md): the rectangle metric scores only predictions whose
-- scene has at least one positive ground-truth rectangle in `matches`; the others (no positive
-- label, or not evaluated at all) are left out of rect_accuracy and of the three agreement
-- counts. Physical success needs no label: it is over every executed prediction.
--
-- Inputs: `executions` and `matches` (see sql/closed_loop.sql).
-- Output: n_predictions, n_executed, n_lifted, success_rate = n_lifted / n_executed,
-- success_lo and success_hi (the 95 % Wilson score interval of success_rate, z = 1.96),
-- n_rect_scored (predictions with a positive ground truth in `matches`), n_no_positive
-- (evaluated, but the scene has no positive label), n_not_evaluated (no `matches` rows),
-- n_rect_correct, rect_accuracy = n_rect_correct / n_rect_scored (the standard cell; NULL when
-- nothing is scored), and among the scored ones n_both, n_rect_only (a "correct" rectangle
-- that fails to lift the object) and n_lift_only (lifted although the rectangle metric calls
-- it wrong).
--
-- Wilson interval of k successes in n trials: (k + z²/2 ± z·sqrt(k(n − k)/n + z²/4)) / (n + z²).
WITH rect AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset, scene_id,
    count(iou) AS n_gt,
    max(CASE WHEN iou > 0.25 AND angle_diff_deg < 30 THEN 1 ELSE 0 END) AS rect_ok
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
s AS (
  SELECT
    e.run_id, e.phase, e.epoch, e.checkpoint, e.subset,
    CASE WHEN e.executed THEN 1 ELSE 0 END AS ran,
    CASE WHEN e.executed AND e.success THEN 1 ELSE 0 END AS lift,
    CASE WHEN r.n_gt > 0 THEN 1 ELSE 0 END AS scored,
    CASE WHEN r.n_gt = 0 THEN 1 ELSE 0 END AS no_positive,
    CASE WHEN r.n_gt IS NULL THEN 1 ELSE 0 END AS not_evaluated,
    CASE WHEN r.n_gt > 0 THEN r.rect_ok ELSE 0 END AS rect
  FROM executions e
  LEFT JOIN rect r
    ON e.run_id = r.run_id AND e.phase = r.phase AND e.epoch = r.epoch
    AND e.checkpoint = r.checkpoint AND e.subset = r.subset AND e.scene_id = r.scene_id
),
g AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset,
    count(*) AS n_predictions,
    sum(ran) AS n_executed,
    sum(lift) AS n_lifted,
    sum(scored) AS n_rect_scored,
    sum(no_positive) AS n_no_positive,
    sum(not_evaluated) AS n_not_evaluated,
    sum(rect) AS n_rect_correct,
    sum(rect * lift) AS n_both,
    sum(rect * (1 - lift)) AS n_rect_only,
    sum(scored * (1 - rect) * lift) AS n_lift_only
  FROM s
  GROUP BY run_id, phase, epoch, checkpoint, subset
)
SELECT
  run_id, phase, epoch, checkpoint, subset,
  n_predictions, n_executed, n_lifted,
  CASE WHEN n_executed > 0 THEN CAST(n_lifted AS DOUBLE) / n_executed END AS success_rate,
  CASE WHEN n_executed > 0 THEN
    greatest(0.0, (n_lifted + 1.959964 * 1.959964 / 2
      - 1.959964 * sqrt(CAST(n_lifted AS DOUBLE) * (n_executed - n_lifted) / n_executed
                        + 1.959964 * 1.959964 / 4))
    / (n_executed + 1.959964 * 1.959964)) END AS success_lo,
  CASE WHEN n_executed > 0 THEN
    least(1.0, (n_lifted + 1.959964 * 1.959964 / 2
      + 1.959964 * sqrt(CAST(n_lifted AS DOUBLE) * (n_executed - n_lifted) / n_executed
                        + 1.959964 * 1.959964 / 4))
    / (n_executed + 1.959964 * 1.959964)) END AS success_hi,
  n_rect_scored, n_no_positive, n_not_evaluated, n_rect_correct,
  CASE WHEN n_rect_scored > 0 THEN CAST(n_rect_correct AS DOUBLE) / n_rect_scored END
    AS rect_accuracy,
  n_both, n_rect_only, n_lift_only
FROM g
ORDER BY run_id, phase, epoch, checkpoint, subset
