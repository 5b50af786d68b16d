//! xView: one GeoJSON FeatureCollection for all images; each feature has `properties.image_id`
//! (the image file name), `properties.type_id` (the class, see [`XVIEW_CLASSES`]) and
//! `properties.bounds_imcoords` (`"x1,y1,x2,y2"`, pixels).
//!
//! The released labels also use two ids outside the class table (75 and 82) that the xView
//! authors never documented and every toolkit drops; they are skipped with a warning. Any other
//! unknown id is an error.

use std::{collections::BTreeMap, path::Path};

use serde_json::Value;

use super::DataError;
use crate::{
    category::{XVIEW_CLASSES, xview_category},
    geometry::Point,
    scene::LabeledObject,
};

/// Undocumented ids in the released xView labels, dropped by convention.
const UNDOCUMENTED_IDS: [u64; 2] = [75, 82];

/// Parses xView GeoJSON text into objects per image id; `path` only names the file in errors.
pub fn parse_xview(text: &str, path: &Path) -> Result<BTreeMap<String, Vec<LabeledObject>>, DataError> {
    let err = |line: usize, msg: String| DataError::Parse { path: path.to_path_buf(), line, msg };
    let root: Value = serde_json::from_str(text).map_err(|e| err(e.line(), format!("not JSON: {e}")))?;
    let features =
        root.get("features").and_then(Value::as_array).ok_or_else(|| err(0, "no `features` array".into()))?;
    let mut out: BTreeMap<String, Vec<LabeledObject>> = BTreeMap::new();
    let mut skipped = 0usize;
    for (i, f) in features.iter().enumerate() {
        let n = i + 1;
        let props = f.get("properties").ok_or_else(|| err(n, format!("feature {n} has no properties")))?;
        let image_id = props
            .get("image_id")
            .and_then(Value::as_str)
            .ok_or_else(|| err(n, format!("feature {n} has no image_id")))?;
        let type_id = props
            .get("type_id")
            .and_then(Value::as_u64)
            .ok_or_else(|| err(n, format!("feature {n} has no integer type_id")))?;
        let bounds = props
            .get("bounds_imcoords")
            .and_then(Value::as_str)
            .ok_or_else(|| err(n, format!("feature {n} has no bounds_imcoords string")))?;
        let Some(category) = u32::try_from(type_id).ok().and_then(xview_category) else {
            if UNDOCUMENTED_IDS.contains(&type_id) {
                skipped += 1;
                continue;
            }
            let known = XVIEW_CLASSES.iter().map(|(id, name)| format!("{id}={name}")).collect::<Vec<_>>().join(", ");
            return Err(DataError::UnknownCategory {
                path: path.to_path_buf(),
                line: n,
                name: type_id.to_string(),
                known,
            });
        };
        let v: Vec<f32> = bounds
            .split(',')
            .map(|s| s.trim().parse::<f32>())
            .collect::<Result<_, _>>()
            .map_err(|_| err(n, format!("feature {n}: bounds_imcoords {bounds:?} is not four numbers")))?;
        let [x0, y0, x1, y1] = v[..] else {
            return Err(err(n, format!("feature {n}: bounds_imcoords {bounds:?} is not four numbers")));
        };
        if !(x1 >= x0 && y1 >= y0) {
            return Err(err(n, format!("feature {n}: bounds_imcoords {bounds:?} has x2 < x1 or y2 < y1")));
        }
        let polygon = vec![Point::new(x0, y0), Point::new(x1, y0), Point::new(x1, y1), Point::new(x0, y1)];
        out.entry(image_id.to_string()).or_default().push(LabeledObject {
            category,
            polygon,
            difficult: false,
            truncated: false,
        });
    }
    if skipped > 0 {
        tracing::warn!(file = %path.display(), skipped, "skipped features with undocumented xView type ids 75/82");
    }
    Ok(out)
}
