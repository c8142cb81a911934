-- Closed loop, per run, phase, epoch, checkpoint and subset: the physical grasp success rate of
-- the executed top-1 predictions beside their rectangle accuracy, and how often the two
-- disagree.
--
-- Inputs: `executions` and `matches` (see sql/closed_loop.sql).
-- Output: n_predictions, n_executed, n_lifted, success_rate = n_lifted / n_executed,
-- n_rect_correct, rect_accuracy = n_rect_correct / n_predictions (the standard cell),
-- n_both, n_rect_only (a "correct" rectangle that fails to lift the object) and n_lift_only
-- (lifted although the rectangle metric calls it wrong).
WITH rect AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset, scene_id,
    max(CASE WHEN iou > 0.25 AND angle_diff_deg < 30 THEN 1 ELSE 0 END) AS rect_ok
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
s AS (
  SELECT
    e.run_id, e.phase, e.epoch, e.checkpoint, e.subset,
    CASE WHEN e.executed THEN 1 ELSE 0 END AS ran,
    CASE WHEN e.executed AND e.success THEN 1 ELSE 0 END AS lift,
    coalesce(r.rect_ok, 0) AS rect
  FROM executions e
  LEFT JOIN rect r
    ON e.run_id = r.run_id AND e.phase = r.phase AND e.epoch = r.epoch
    AND e.checkpoint = r.checkpoint AND e.subset = r.subset AND e.scene_id = r.scene_id
)
SELECT
  run_id, phase, epoch, checkpoint, subset,
  count(*) AS n_predictions,
  sum(ran) AS n_executed,
  sum(lift) AS n_lifted,
  CASE WHEN sum(ran) > 0 THEN sum(lift) * 1.0 / sum(ran) END AS success_rate,
  sum(rect) AS n_rect_correct,
  sum(rect) * 1.0 / count(*) AS rect_accuracy,
  sum(rect * lift) AS n_both,
  sum(rect * (1 - lift)) AS n_rect_only,
  sum((1 - rect) * lift) AS n_lift_only
FROM s
GROUP BY run_id, phase, epoch, checkpoint, subset
ORDER BY run_id, phase, epoch, checkpoint, subset
