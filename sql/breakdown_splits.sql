-- Accuracy by split scheme and fold, at the standard cell (IoU > 0.25, angle < 30°): for each
-- scheme/fold of `splits`, the predicted images that this scheme puts in the same subset as
-- the prediction's (e.g. the val predictions on the scenes object_wise fold 0 holds out).
--
-- Inputs: `matches` and `splits`. Output: one row per run_id, phase, epoch, checkpoint, subset,
-- scheme and fold with n_images, n_correct, accuracy.
WITH per_image AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
)
SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold,
       count(*) AS n_images,
       count(*) FILTER (WHERE p.correct) AS n_correct,
       CAST(count(*) FILTER (WHERE p.correct) AS DOUBLE) / count(*) AS accuracy
FROM per_image p JOIN splits s ON s.scene_id = p.scene_id AND s.subset = p.subset
GROUP BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold
ORDER BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold
