-- Accuracy heatmap over the threshold grid.
--
-- The share of images whose top-1 prediction matches ANY ground-truth rectangle with
-- IoU > t_iou AND angle difference < t_ang (both strict, the rectangle metric), for
-- t_iou = 0.05, 0.10, …, 0.50 and t_ang = 5°, 10°, …, 50°.
--
-- The accuracy rule (schemas/README.md, the trainer's `accuracy` too): accuracy is over the
-- images whose scene has at least one positive ground-truth rectangle; an image without one
-- cannot be right or wrong, so it is left out and counted in n_no_positive.
--
-- Input: `matches` (the `evaluate` stage: one row per prediction × ground-truth rectangle of
-- its scene; a prediction whose scene has no ground truth has one row with NULL iou).
-- Output: one row per run_id, phase, epoch, checkpoint, subset, t_iou, t_ang with
-- n_images (the predicted images with a positive ground truth), n_no_positive (the predicted
-- images without one, excluded), n_correct and accuracy = n_correct / n_images (NULL when
-- n_images is 0). The standard cell is (t_iou 0.25, t_ang 30).
--
-- How: one pass over `matches` keeps, per image, the best IoU among its ground truths within
-- each of the 10 angle thresholds (m05 … m50) and its number of ground truths; an image is
-- correct at (t_iou, t_ang) iff that maximum exceeds t_iou. A second pass over the images
-- counts the 100 cells at once, and the 100 counts are unfolded into rows. (Written with CASE
-- rather than FILTER: DataFusion 56's grouped aggregates run about twice as fast that way;
-- `sql/heatmap.slt` checks the result and `grasp bench sql` times it.)
WITH per_image AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset, scene_id,
    max(CASE WHEN angle_diff_deg < 5 THEN iou END) AS m05,
    max(CASE WHEN angle_diff_deg < 10 THEN iou END) AS m10,
    max(CASE WHEN angle_diff_deg < 15 THEN iou END) AS m15,
    max(CASE WHEN angle_diff_deg < 20 THEN iou END) AS m20,
    max(CASE WHEN angle_diff_deg < 25 THEN iou END) AS m25,
    max(CASE WHEN angle_diff_deg < 30 THEN iou END) AS m30,
    max(CASE WHEN angle_diff_deg < 35 THEN iou END) AS m35,
    max(CASE WHEN angle_diff_deg < 40 THEN iou END) AS m40,
    max(CASE WHEN angle_diff_deg < 45 THEN iou END) AS m45,
    max(CASE WHEN angle_diff_deg < 50 THEN iou END) AS m50,
    count(iou) AS n_gt
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
counts AS (
  SELECT
    run_id, phase, epoch, checkpoint, subset,
    sum(CASE WHEN n_gt > 0 THEN 1 ELSE 0 END) AS n_images,
    sum(CASE WHEN n_gt > 0 THEN 0 ELSE 1 END) AS n_no_positive,
    -- Cell (i, j) of the grid is element i * 10 + j + 1.
    make_array(
      -- t_iou 0.05, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.05 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.05 THEN 1 ELSE 0 END),
      -- t_iou 0.10, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.10 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.10 THEN 1 ELSE 0 END),
      -- t_iou 0.15, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.15 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.15 THEN 1 ELSE 0 END),
      -- t_iou 0.20, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.20 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.20 THEN 1 ELSE 0 END),
      -- t_iou 0.25, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.25 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.25 THEN 1 ELSE 0 END),
      -- t_iou 0.30, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.30 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.30 THEN 1 ELSE 0 END),
      -- t_iou 0.35, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.35 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.35 THEN 1 ELSE 0 END),
      -- t_iou 0.40, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.40 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.40 THEN 1 ELSE 0 END),
      -- t_iou 0.45, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.45 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.45 THEN 1 ELSE 0 END),
      -- t_iou 0.50, t_ang 5 … 50
      sum(CASE WHEN m05 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m10 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m15 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m20 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m25 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m30 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m35 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m40 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m45 > 0.50 THEN 1 ELSE 0 END), sum(CASE WHEN m50 > 0.50 THEN 1 ELSE 0 END)
    ) AS n_correct
  FROM per_image
  GROUP BY run_id, phase, epoch, checkpoint, subset
),
iou_thresholds AS (
  SELECT column1 AS i, column2 AS t_iou FROM (VALUES (0, 0.05), (1, 0.10), (2, 0.15), (3, 0.20), (4, 0.25), (5, 0.30), (6, 0.35), (7, 0.40), (8, 0.45), (9, 0.50))
),
angle_thresholds AS (
  SELECT column1 AS j, column2 AS t_ang FROM (VALUES (0, 5), (1, 10), (2, 15), (3, 20), (4, 25), (5, 30), (6, 35), (7, 40), (8, 45), (9, 50))
),
cells AS (
  SELECT
    c.run_id, c.phase, c.epoch, c.checkpoint, c.subset, t.t_iou, a.t_ang, c.n_images,
    c.n_no_positive,
    array_element(c.n_correct, t.i * 10 + a.j + 1) AS n_correct
  FROM counts c CROSS JOIN iou_thresholds t CROSS JOIN angle_thresholds a
)
SELECT
  run_id, phase, epoch, checkpoint, subset, t_iou, t_ang, n_images, n_no_positive, n_correct,
  CASE WHEN n_images > 0 THEN CAST(n_correct AS DOUBLE) / n_images END AS accuracy
FROM cells
ORDER BY run_id, phase, epoch, checkpoint, subset, t_iou, t_ang
