//! grasp's scalar UDFs, as small `ScalarUDFImpl` structs with an array path.
//!
//! - `grasp_iou(x1, y1, w1, h1, t1, x2, y2, w2, h2, t2)`: exact IoU of two rotated rectangles.
//! - `grasp_iou_raster(…)`: the GG-CNN-compatible pixel-raster IoU.
//! - `angle_diff_deg(t1, t2)`: angle difference of two grasp angles (radians) modulo 180°, in
//!   degrees, in [0, 90].
//!
//! Any NULL argument gives NULL.

use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, Float64Builder};
use arrow::datatypes::DataType;
use datafusion::common::cast::as_float64_array;
use datafusion::error::Result;
use datafusion::logical_expr::{
    ColumnarValue, ScalarFunctionArgs, ScalarUDF, ScalarUDFImpl, Signature, Volatility,
};
use datafusion::prelude::SessionContext;
use grasp_geom::{GraspRect, angle_diff_rad, iou_exact, iou_raster};

/// Registers every grasp UDF in a session.
pub fn register(ctx: &SessionContext) {
    ctx.register_udf(ScalarUDF::from(RectIou::new(IouKind::Exact)));
    ctx.register_udf(ScalarUDF::from(RectIou::new(IouKind::Raster)));
    ctx.register_udf(ScalarUDF::from(AngleDiffDeg::new()));
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum IouKind {
    Exact,
    Raster,
}

/// IoU of two rectangles given as 5 columns each.
#[derive(Debug, PartialEq, Eq, Hash)]
struct RectIou {
    kind: IouKind,
    signature: Signature,
}

impl RectIou {
    fn new(kind: IouKind) -> Self {
        RectIou {
            kind,
            signature: Signature::uniform(10, vec![DataType::Float64], Volatility::Immutable),
        }
    }
}

fn float_arrays(args: &ScalarFunctionArgs) -> Result<(Vec<ArrayRef>, bool)> {
    let all_scalar = args
        .args
        .iter()
        .all(|a| matches!(a, ColumnarValue::Scalar(_)));
    Ok((ColumnarValue::values_to_arrays(&args.args)?, all_scalar))
}

fn finish(out: Float64Array, all_scalar: bool) -> Result<ColumnarValue> {
    let array: ArrayRef = Arc::new(out);
    if all_scalar {
        Ok(ColumnarValue::Scalar(
            datafusion::scalar::ScalarValue::try_from_array(&array, 0)?,
        ))
    } else {
        Ok(ColumnarValue::Array(array))
    }
}

impl ScalarUDFImpl for RectIou {
    fn name(&self) -> &str {
        match self.kind {
            IouKind::Exact => "grasp_iou",
            IouKind::Raster => "grasp_iou_raster",
        }
    }

    fn signature(&self) -> &Signature {
        &self.signature
    }

    fn return_type(&self, _arg_types: &[DataType]) -> Result<DataType> {
        Ok(DataType::Float64)
    }

    fn invoke_with_args(&self, args: ScalarFunctionArgs) -> Result<ColumnarValue> {
        let (arrays, all_scalar) = float_arrays(&args)?;
        let cols = arrays
            .iter()
            .map(|a| as_float64_array(a))
            .collect::<Result<Vec<&Float64Array>>>()?;
        let n = cols.iter().map(|c| Array::len(*c)).max().unwrap_or(0);
        let mut out = Float64Builder::with_capacity(n);
        let rect = |i: usize, o: usize| {
            GraspRect::new(
                cols[o].value(i),
                cols[o + 1].value(i),
                cols[o + 2].value(i),
                cols[o + 3].value(i),
                cols[o + 4].value(i),
            )
        };
        for i in 0..n {
            if cols.iter().any(|c| c.is_null(i)) {
                out.append_null();
                continue;
            }
            let (a, b) = (rect(i, 0), rect(i, 5));
            out.append_value(match self.kind {
                IouKind::Exact => iou_exact(&a, &b),
                IouKind::Raster => iou_raster(&a, &b, None),
            });
        }
        finish(out.finish(), all_scalar)
    }
}

/// Angle difference modulo 180°, in degrees.
#[derive(Debug, PartialEq, Eq, Hash)]
struct AngleDiffDeg {
    signature: Signature,
}

impl AngleDiffDeg {
    fn new() -> Self {
        AngleDiffDeg {
            signature: Signature::uniform(2, vec![DataType::Float64], Volatility::Immutable),
        }
    }
}

impl ScalarUDFImpl for AngleDiffDeg {
    fn name(&self) -> &'static str {
        "angle_diff_deg"
    }

    fn signature(&self) -> &Signature {
        &self.signature
    }

    fn return_type(&self, _arg_types: &[DataType]) -> Result<DataType> {
        Ok(DataType::Float64)
    }

    fn invoke_with_args(&self, args: ScalarFunctionArgs) -> Result<ColumnarValue> {
        let (arrays, all_scalar) = float_arrays(&args)?;
        let a = as_float64_array(&arrays[0])?;
        let b = as_float64_array(&arrays[1])?;
        let out: Float64Array = a
            .iter()
            .zip(b.iter())
            .map(|(a, b)| Some(angle_diff_rad(a?, b?).to_degrees()))
            .collect();
        finish(out, all_scalar)
    }
}
