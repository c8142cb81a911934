-- Closed loop, per scene: each executed prediction's physical outcome beside its rectangle
-- verdict, so the two can be related.
--
-- Inputs: `executions` (the `execute` stage: one row per prediction run as a gripper trial on
-- its simulated scene) and `matches` (the `evaluate` stage: the same predictions against every
-- ground-truth rectangle of their scenes).
-- Output: one row per execution with `rect_correct` (top-1 rectangle matches some ground
-- truth at the standard cell, IoU > 0.25 and angle < 30°; NULL when it cannot be scored: the
-- scene has no positive ground truth, or the evaluate stage did not see the prediction, the
-- accuracy rule of schemas/README.md), `n_gt` (positive ground-truth rectangles of the scene
-- in `matches`; NULL when not evaluated), `best_iou`, `executed` (false: the trial could not run, see `error`),
-- `lifted` (the gripper still held the object after the lift) and `lifted_height_m`.
WITH rect AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset, scene_id,
    CASE WHEN count(iou) > 0
         THEN max(CASE WHEN iou > 0.25 AND angle_diff_deg < 30 THEN 1 ELSE 0 END) = 1
    END AS rect_correct,
    count(iou) AS n_gt,
    max(iou) AS best_iou
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
)
SELECT
  e.run_id, e.phase, e.epoch, e.checkpoint, e.subset, e.scene_id,
  r.rect_correct, r.n_gt, r.best_iou, e.executed, e.success AS lifted, e.lifted_height_m, e.error
FROM executions e
LEFT JOIN rect r
  ON e.run_id = r.run_id AND e.phase = r.phase AND e.epoch = r.epoch
  AND e.checkpoint = r.checkpoint AND e.subset = r.subset AND e.scene_id = r.scene_id
ORDER BY e.run_id, e.phase, e.epoch, e.checkpoint, e.subset, e.scene_id
