-- Prediction overlays: per run and subset, the predictions of one checkpoint with their best
-- match: the best checkpoint (the model the stage hands on), else the latest epoch's. One row
-- per prediction, numbered k (from 1, by scene_id) within its run and subset; the report keeps
-- up to n tiles of each: `WHERE k <= n ORDER BY run_id, subset, k` around this query.
-- evaluated: whether the evaluate stage took the prediction's run and phase at all; n_gt: the
-- positive ground-truth rectangles evaluate matched it with (0: none in its inputs).
--
-- Inputs: `predictions`, `matches`, `scenes`.
WITH chosen AS (
  SELECT run_id, epoch, checkpoint FROM (
    SELECT run_id, epoch, checkpoint,
           row_number() OVER (
             PARTITION BY run_id
             ORDER BY CASE WHEN checkpoint = 'best' THEN 0 ELSE 1 END, epoch DESC,
                      CASE checkpoint WHEN 'last' THEN 0 WHEN 'middle' THEN 1 ELSE 2 END
           ) AS r
    FROM (SELECT DISTINCT run_id, epoch, checkpoint FROM predictions)
  ) WHERE r = 1
),
evaluated AS (
  SELECT DISTINCT run_id, phase FROM matches
),
best AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         count(iou) AS n_gt,
         max(iou) AS best_iou,
         first_value(angle_diff_deg ORDER BY iou DESC NULLS LAST, angle_diff_deg) AS angle_err_deg,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
picked AS (
  SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, p.scene_id,
         p.x_px, p.y_px, p.width_px, p.jaw_px, p.theta_rad,
         row_number() OVER (PARTITION BY p.run_id, p.subset ORDER BY p.scene_id) AS k
  FROM predictions p
  JOIN chosen c ON c.run_id = p.run_id AND c.epoch = p.epoch AND c.checkpoint = p.checkpoint
),
-- One copy of each scene (the label stage publishes the scenes of simulate again).
scene AS (
  SELECT scene_id, source, object_id, rgb['bytes'] AS png,
         row_number() OVER (PARTITION BY scene_id) AS copy
  FROM scenes
)
SELECT pk.run_id, pk.phase, pk.epoch, pk.checkpoint, pk.subset, pk.scene_id,
       s.source, s.object_id, s.png,
       pk.x_px, pk.y_px, pk.width_px, pk.jaw_px, pk.theta_rad,
       e.run_id IS NOT NULL AS evaluated, b.n_gt, b.best_iou, b.angle_err_deg, b.correct,
       pk.k
FROM picked pk
JOIN scene s ON s.scene_id = pk.scene_id AND s.copy = 1
LEFT JOIN evaluated e ON e.run_id = pk.run_id AND e.phase = pk.phase
LEFT JOIN best b
  ON b.run_id = pk.run_id AND b.phase = pk.phase AND b.epoch = pk.epoch
 AND b.checkpoint = pk.checkpoint AND b.subset = pk.subset AND b.scene_id = pk.scene_id
ORDER BY pk.run_id, pk.subset, pk.k
