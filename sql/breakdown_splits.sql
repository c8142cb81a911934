-- Accuracy by split scheme and fold, at the standard cell (IoU > 0.25, angle < 30°): for each
-- scheme/fold of `splits`, the predicted images that this scheme puts in the same subset as
-- the prediction's (e.g. the val predictions on the scenes object_wise fold 0 holds out).
--
-- The accuracy rule (schemas/README.md): over the images whose scene has at least one positive
-- ground-truth rectangle; the others are counted in n_no_positive. A split row that several
-- stages publish counts once.
--
-- Inputs: `matches` and `splits`. Output: one row per run_id, phase, epoch, checkpoint, subset,
-- scheme and fold with n_images, n_no_positive, n_correct, accuracy (NULL when n_images is 0).
WITH per_image AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         count(iou) > 0 AS labelled,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
sp AS (
  SELECT DISTINCT scene_id, scheme, fold, subset FROM splits
)
SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold,
       count(*) FILTER (WHERE p.labelled) AS n_images,
       count(*) FILTER (WHERE NOT p.labelled) AS n_no_positive,
       count(*) FILTER (WHERE p.labelled AND p.correct) AS n_correct,
       CAST(count(*) FILTER (WHERE p.labelled AND p.correct) AS DOUBLE)
         / nullif(count(*) FILTER (WHERE p.labelled), 0) AS accuracy
FROM per_image p JOIN sp s ON s.scene_id = p.scene_id AND s.subset = p.subset
GROUP BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold
ORDER BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, s.scheme, s.fold
