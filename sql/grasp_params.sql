-- Dataset card: histograms of the positive grasp rectangles' parameters, per source.
--
-- Inputs: `grasps` (success = true) and `scenes` (for the source). Output: one row per
-- parameter, source and bin with bin_lo ≤ value < bin_hi and the count n. Parameters and bin
-- widths: width_px (gripper opening, 10 px), jaw_px (finger-pad size, 5 px), theta_deg
-- (opening-axis angle, degrees in [−90, 90), 10°). A scene or grasp row that several stages
-- publish counts once (distinct scene_id; distinct grasp content).
WITH s AS (
  SELECT scene_id, min(source) AS source FROM scenes GROUP BY scene_id
),
gr AS (
  SELECT DISTINCT scene_id, grasp_index, x_px, y_px, width_px, jaw_px, theta_rad, label_source
  FROM grasps
  WHERE success
),
g AS (
  SELECT s.source, gr.width_px, gr.jaw_px, degrees(gr.theta_rad) AS theta_deg
  FROM gr JOIN s ON s.scene_id = gr.scene_id
),
long AS (
  SELECT source, 'width_px' AS parameter, 10.0 AS bin_width, width_px AS value FROM g
  UNION ALL SELECT source, 'jaw_px', 5.0, jaw_px FROM g
  UNION ALL SELECT source, 'theta_deg', 10.0, theta_deg FROM g
)
SELECT parameter, source,
       floor(value / bin_width) * bin_width AS bin_lo,
       floor(value / bin_width) * bin_width + bin_width AS bin_hi,
       count(*) AS n
FROM long
GROUP BY parameter, source, bin_width, floor(value / bin_width)
ORDER BY parameter, source, bin_lo
