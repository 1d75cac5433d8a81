//! Checks of the numbers in calibration files, so a file that parses but
//! cannot be physical (a NaN focal length, a rotation that is not one) is
//! refused on load with the field named, never used.

/// Largest |R^T R - I| entry and |det R - 1| a file's rotation may show:
/// loose enough for printed decimals, tight enough that a typo fails.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// Every value of `field` is finite.
pub fn finite(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("field `{field}`: {v} is not a finite number")),
        None => Ok(()),
    }
}

/// `value` of `field` is finite and above zero.
pub fn positive(field: &str, value: f64, unit: &str) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "field `{field}`: must be a positive number of {unit}, got {value}"
        ))
    }
}

/// `field` is a proper rotation (row-major): finite, orthonormal, det +1.
pub fn rotation(field: &str, r: &[[f64; 3]; 3]) -> Result<(), String> {
    finite(field, r.as_flattened())?;
    let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
    let off = (m.transpose() * m - nalgebra::Matrix3::identity()).amax();
    let det = m.determinant();
    if off > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(format!(
            "field `{field}`: not a rotation (|R^T R - I| = {off:.2e}, det = {det:.6})"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_pass_and_what_is_not_one_is_named() {
        let (c, s) = (0.6, 0.8);
        assert!(rotation("r", &[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).is_ok());
        let mirror = rotation("r", &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
        assert!(mirror.unwrap_err().contains("field `r`: not a rotation"));
        let scaled = rotation("r", &[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(scaled.is_err());
        let nan = rotation(
            "left.r",
            &[[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        );
        assert!(nan
            .unwrap_err()
            .contains("`left.r`: NaN is not a finite number"));
        assert!(positive("fx_px", 0.0, "pixels")
            .unwrap_err()
            .contains("positive number of pixels"));
    }
}
