-- Learning curves: each training metric per epoch, train vs validation (and test when logged),
-- per run and phase.
--
-- Input: `metrics` (one row per run, phase, epoch and subset). Output: one row per run_id,
-- phase, metric and epoch with the metric's value on each subset (NULL where that subset did
-- not log it). Metrics: loss, mse, rmse (normalised targets), mean_iou, mean_angle_err_deg
-- (degrees), accuracy (share correct at IoU > 0.25 and angle < 30°). Rows where no subset has
-- a value are left out. `first_epoch` is the phase's first epoch in the run: order phases by it.
WITH long AS (
  SELECT run_id, phase, epoch, subset, 'loss' AS metric, loss AS value FROM metrics
  UNION ALL SELECT run_id, phase, epoch, subset, 'mse', mse FROM metrics
  UNION ALL SELECT run_id, phase, epoch, subset, 'rmse', rmse FROM metrics
  UNION ALL SELECT run_id, phase, epoch, subset, 'mean_iou', mean_iou FROM metrics
  UNION ALL SELECT run_id, phase, epoch, subset, 'mean_angle_err_deg', mean_angle_err_deg FROM metrics
  UNION ALL SELECT run_id, phase, epoch, subset, 'accuracy', accuracy FROM metrics
),
phases AS (
  SELECT run_id, phase, min(epoch) AS first_epoch FROM metrics GROUP BY run_id, phase
)
SELECT l.run_id, l.phase, p.first_epoch, l.metric, l.epoch,
       avg(l.value) FILTER (WHERE l.subset = 'train') AS train,
       avg(l.value) FILTER (WHERE l.subset = 'val') AS val,
       avg(l.value) FILTER (WHERE l.subset = 'test') AS test
FROM long l JOIN phases p ON p.run_id = l.run_id AND p.phase = l.phase
WHERE l.value IS NOT NULL
GROUP BY l.run_id, l.phase, p.first_epoch, l.metric, l.epoch
ORDER BY l.run_id, l.metric, p.first_epoch, l.phase, l.epoch
