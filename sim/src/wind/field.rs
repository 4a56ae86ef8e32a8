//! The RotorS custom static wind field: its text format and its exact look-up.
//!
//! # Attribution
//!
//! The format, the look-up rule and the shipped data file `data/wind_field_hemicyl.txt` come from
//! the RotorS MAV simulator, [ethz-asl/rotors_simulator](https://github.com/ethz-asl/rotors_simulator)
//! (`rotors_gazebo_plugins/src/gazebo_wind_plugin.cpp` and
//! `rotors_gazebo/models/hemicyl/wind_field_hemicyl.txt`), Apache License 2.0,
//! Copyright ETH Zurich, Autonomous Systems Lab (ASL). The data file is shipped unmodified.
//!
//! # Format
//!
//! The file is a sequence of whitespace-separated tokens. A token ending in `:` starts a key; the
//! tokens up to the next key are its values. RotorS writes each key on its own line and its values
//! on the next line, but only the token structure matters here.
//!
//! | key | values |
//! |---|---|
//! | `min_x`, `min_y` | one number: the (x, y) of grid vertex (0, 0), ENU metres |
//! | `res_x`, `res_y` | one number > 0: the horizontal grid spacing, metres |
//! | `n_x`, `n_y` | one integer >= 2: the number of vertices along x and y |
//! | `vertical_spacing_factors` | `n_z` >= 2 strictly increasing numbers (normally 0 to 1); `n_z` is their count |
//! | `bottom_z`, `top_z` | `n_x * n_y` numbers, column (i, j) at index `i + j * n_x`, `top_z > bottom_z` |
//! | `u`, `v`, `w` | `n_x * n_y * n_z` numbers (ENU m/s), vertex (i, j, k) at index `i + j * n_x + k * n_x * n_y` |
//!
//! Vertex (i, j, k) lies at `x = min_x + res_x * i`, `y = min_y + res_y * j` and, the grid following
//! the terrain, `z = bottom_z + (top_z - bottom_z) * vertical_spacing_factors[k]` of its column.
//! Unknown keys are skipped, as RotorS does (it prints a warning); their names are kept in
//! [`WindField::ignored_keys`]. Everything else is validated and reported as a [`WindFieldError`]
//! naming the key, so a truncated file fails with [`WindFieldError::WrongLength`] or
//! [`WindFieldError::MissingKey`].
//!
//! # Look-up ([`WindField::velocity_at`]), as in RotorS's `GazeboWindPlugin::OnUpdate`
//!
//! 1. `x_inf = floor((p.x - min_x) / res_x)`, `y_inf` likewise; an index equal to `n - 1` is lowered
//!    to `n - 2`; `x_sup = x_inf + 1`, `y_sup = y_inf + 1`. The point is outside unless
//!    `x_inf >= 0`, `x_sup <= n_x - 1`, `y_inf >= 0` and `y_sup <= n_y - 1`. Note what the lowering
//!    implies: the last cell reaches one cell beyond the last vertex, so a point with
//!    `max_x <= x < max_x + res_x` (`max_x = min_x + (n_x - 1) * res_x`) is inside and its value is
//!    extrapolated linearly from the last cell; only `x >= max_x + res_x` is outside (same for y).
//! 2. The eight surrounding vertices form four columns, in RotorS order (x_inf, y_inf),
//!    (x_sup, y_inf), (x_inf, y_sup), (x_sup, y_sup). In each column c,
//!    `f_c = (p.z - bottom_z_c) / (top_z_c - bottom_z_c)`. The point is outside unless
//!    `max f_c >= 0` and `min f_c <= 1`.
//! 3. Levels of column c: (0, 1) if `f_c < 0`; (n_z - 2, n_z - 1) if `f_c >= 1`; otherwise the `k`
//!    with `vsf[k] <= f_c < vsf[k + 1]`. RotorS finds it by a linear search and assumes the factors
//!    increase; this module requires them to increase strictly, which makes the binary search used
//!    here pick the same `k`. If no such `k` exists (only possible when `vsf[0] > 0` or
//!    `vsf[n_z - 1] < 1`) RotorS keeps its initial levels (0, n_z - 1), and so does this module.
//! 4. Three stages of `v0 + (v1 - v0) / (p1 - p0) * (pos - p0)` (which extrapolates linearly
//!    outside `[p0, p1]`): along z in each column between that column's own two level heights, then
//!    along x for the y_inf row and the y_sup row, then along y.
//!
//! Outside the grid RotorS uses `wind_speed_mean * wind_direction`; that is the caller's business,
//! [`WindField::velocity_at`] returns `None` there.
//!
//! # Known deviations from RotorS
//!
//! * The column factors `f_c` are computed in `f64`; RotorS stores them in `f32`. This can only
//!   change which level pair is chosen for points within `f32` rounding of a level height (where
//!   both pairs give nearly the same value anyway).
//! * RotorS reads every number of the file into an `f32`; this module keeps the `f64` nearest to the
//!   decimal text, so vertex values and heights differ from RotorS's by at most about 6e-8 relative.
//!   Together with the first item this moves looked-up hemicyl velocities by at most about 1e-5 m/s
//!   (9e-6 m/s found at 30,000 points against a transcription of the C++ with `f32` rounding).
//! * A point less than one cell left of `min_x` (or below `min_y`) makes RotorS convert a negative
//!   floor to `size_t`; the wrapped `x_sup` becomes 0 and RotorS then reads out of bounds (undefined
//!   behaviour). Such points, like every point with a negative index, are outside here.
//! * NaN coordinates are outside here (RotorS's behaviour for them is undefined).

use std::path::Path;

use nalgebra::Vector3;

pub use crate::error::WindFieldError;

/// A RotorS custom static wind field: a terrain-following grid of wind velocities.
///
/// See the [module documentation](self) for the format and the look-up rule.
#[derive(Debug, Clone, PartialEq)]
pub struct WindField {
    min_x: f64,
    min_y: f64,
    res_x: f64,
    res_y: f64,
    n_x: usize,
    n_y: usize,
    /// `vertical_spacing_factors`, `n_z` values, strictly increasing.
    vsf: Vec<f64>,
    /// Per column, index `i + j * n_x`.
    bottom_z: Vec<f64>,
    /// Per column, index `i + j * n_x`; `top_z > bottom_z`.
    top_z: Vec<f64>,
    /// Per vertex, index `i + j * n_x + k * n_x * n_y`.
    u: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    ignored_keys: Vec<String>,
}

const MIN_X: &str = "min_x";
const MIN_Y: &str = "min_y";
const N_X: &str = "n_x";
const N_Y: &str = "n_y";
const RES_X: &str = "res_x";
const RES_Y: &str = "res_y";
const VSF: &str = "vertical_spacing_factors";
const BOTTOM_Z: &str = "bottom_z";
const TOP_Z: &str = "top_z";
const U: &str = "u";
const V: &str = "v";
const W: &str = "w";

/// The keys RotorS reads, in the order they are validated.
const KEYS: [&str; 12] = [
    MIN_X, MIN_Y, N_X, N_Y, RES_X, RES_Y, VSF, BOTTOM_Z, TOP_Z, U, V, W,
];

/// The embedded hemicyl field (see the module documentation for its origin and licence).
const HEMICYL_TEXT: &str = include_str!("../../data/wind_field_hemicyl.txt");

/// The value tokens of each known key, collected by [`tokenise`].
struct Sections<'a> {
    values: [Option<Vec<&'a str>>; KEYS.len()],
    ignored: Vec<String>,
}

impl<'a> Sections<'a> {
    /// The tokens of key number `slot` of [`KEYS`], or `MissingKey`.
    fn take(&mut self, slot: usize) -> Result<Vec<&'a str>, WindFieldError> {
        self.values[slot]
            .take()
            .ok_or(WindFieldError::MissingKey { key: KEYS[slot] })
    }
}

/// Splits `text` into keys and their value tokens.
fn tokenise(text: &str) -> Result<Sections<'_>, WindFieldError> {
    /// Where the tokens being read belong.
    enum Target {
        /// No key seen yet.
        Start,
        /// A known key, by its slot in [`KEYS`].
        Known(usize),
        /// An unknown key: its values are skipped.
        Ignored,
    }
    let mut sections = Sections {
        values: Default::default(),
        ignored: Vec::new(),
    };
    let mut target = Target::Start;
    for token in text.split_whitespace() {
        if let Some(name) = token.strip_suffix(':') {
            if let Some(slot) = KEYS.iter().position(|&k| k == name) {
                if sections.values[slot].is_some() {
                    return Err(WindFieldError::DuplicateKey {
                        key: name.to_owned(),
                    });
                }
                sections.values[slot] = Some(Vec::new());
                target = Target::Known(slot);
            } else {
                if !sections.ignored.iter().any(|k| k == name) {
                    sections.ignored.push(name.to_owned());
                }
                target = Target::Ignored;
            }
            continue;
        }
        match target {
            Target::Start => {
                return Err(WindFieldError::Invalid {
                    key: "(start of file)".to_owned(),
                    reason: format!(
                        "value `{token}` appears before the first key (expected `key:` first)"
                    ),
                });
            }
            Target::Known(slot) => {
                if let Some(values) = sections.values[slot].as_mut() {
                    values.push(token);
                }
            }
            Target::Ignored => {}
        }
    }
    Ok(sections)
}

/// Parses every token of `key` as a finite `f64`.
fn numbers(key: &str, tokens: &[&str]) -> Result<Vec<f64>, WindFieldError> {
    tokens
        .iter()
        .enumerate()
        .map(|(index, token)| match token.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(WindFieldError::BadNumber {
                key: key.to_owned(),
                index,
                token: (*token).to_owned(),
            }),
        })
        .collect()
}

/// Checks that `key` has exactly `expected` values.
fn check_len(key: &str, expected: usize, found: usize) -> Result<(), WindFieldError> {
    if found == expected {
        Ok(())
    } else {
        Err(WindFieldError::WrongLength {
            key: key.to_owned(),
            expected,
            found,
        })
    }
}

/// Parses the single finite number of `key`.
fn scalar(key: &str, tokens: &[&str]) -> Result<f64, WindFieldError> {
    check_len(key, 1, tokens.len())?;
    Ok(numbers(key, tokens)?[0])
}

/// Parses the single finite number of `key` and requires it to be > 0.
fn positive(key: &str, tokens: &[&str]) -> Result<f64, WindFieldError> {
    let x = scalar(key, tokens)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(invalid(key, format!("must be > 0, found {x}")))
    }
}

/// Parses the single integer of `key` and requires it to be >= 2.
fn count(key: &str, tokens: &[&str]) -> Result<usize, WindFieldError> {
    check_len(key, 1, tokens.len())?;
    let token = tokens[0];
    let n = token.parse::<usize>().map_err(|_| {
        invalid(
            key,
            format!("`{token}` is not a non-negative integer (a vertex count)"),
        )
    })?;
    if n < 2 {
        return Err(invalid(key, format!("must be at least 2, found {n}")));
    }
    Ok(n)
}

fn invalid(key: &str, reason: String) -> WindFieldError {
    WindFieldError::Invalid {
        key: key.to_owned(),
        reason,
    }
}

/// `v0 + (v1 - v0) / (p1 - p0) * (pos - p0)`, RotorS's `LinearInterpolation`, operation for
/// operation (component-wise division, then multiplication).
#[inline]
fn lerp(pos: f64, p0: f64, p1: f64, v0: Vector3<f64>, v1: Vector3<f64>) -> Vector3<f64> {
    v0 + (v1 - v0) / (p1 - p0) * (pos - p0)
}

/// Horizontal cell `(inf, sup)` along one axis, or `None` outside (see step 1 of the module doc).
#[inline]
fn axis_cell(pos: f64, min: f64, res: f64, n: usize) -> Option<(usize, usize)> {
    let cell = ((pos - min) / res).floor();
    // Negative (RotorS's size_t wraps) or beyond the last vertex: outside. NaN fails `contains`.
    if !(0.0..=(n - 1) as f64).contains(&cell) {
        return None;
    }
    // In range [0, n - 1] and integral, so the conversion is exact.
    let mut inf = cell as usize;
    if inf == n - 1 {
        inf = n - 2;
    }
    Some((inf, inf + 1))
}

impl WindField {
    /// Parses a wind field in the RotorS text format (see the module documentation) and
    /// validates it.
    ///
    /// # Errors
    ///
    /// A [`WindFieldError`] naming the offending key: [`MissingKey`](WindFieldError::MissingKey),
    /// [`DuplicateKey`](WindFieldError::DuplicateKey), [`BadNumber`](WindFieldError::BadNumber)
    /// (not a finite number), [`WrongLength`](WindFieldError::WrongLength) (for example a
    /// truncated array) or [`Invalid`](WindFieldError::Invalid) (`n_x`/`n_y` not an integer >= 2,
    /// `res_x`/`res_y` not > 0, fewer than 2 or non-increasing `vertical_spacing_factors`,
    /// `top_z <= bottom_z` in a column, a value before the first key, sizes that overflow).
    pub fn parse(text: &str) -> Result<Self, WindFieldError> {
        let mut s = tokenise(text)?;
        // Slots follow the order of KEYS.
        let min_x = scalar(MIN_X, &s.take(0)?)?;
        let min_y = scalar(MIN_Y, &s.take(1)?)?;
        let n_x = count(N_X, &s.take(2)?)?;
        let n_y = count(N_Y, &s.take(3)?)?;
        let res_x = positive(RES_X, &s.take(4)?)?;
        let res_y = positive(RES_Y, &s.take(5)?)?;

        let vsf = numbers(VSF, &s.take(6)?)?;
        if vsf.len() < 2 {
            return Err(invalid(
                VSF,
                format!("needs at least 2 levels, found {}", vsf.len()),
            ));
        }
        if let Some(k) = (1..vsf.len()).find(|&k| vsf[k] <= vsf[k - 1]) {
            return Err(invalid(
                VSF,
                format!(
                    "values must be strictly increasing (RotorS assumes so), \
                     but value #{k} ({}) <= value #{} ({})",
                    vsf[k],
                    k - 1,
                    vsf[k - 1]
                ),
            ));
        }
        let n_z = vsf.len();

        let n_columns = n_x
            .checked_mul(n_y)
            .ok_or_else(|| invalid(N_Y, format!("n_x * n_y = {n_x} * {n_y} overflows")))?;
        let n_vertices = n_columns.checked_mul(n_z).ok_or_else(|| {
            invalid(
                VSF,
                format!("n_x * n_y * n_z = {n_columns} * {n_z} overflows"),
            )
        })?;

        let bottom_z = numbers(BOTTOM_Z, &s.take(7)?)?;
        check_len(BOTTOM_Z, n_columns, bottom_z.len())?;
        let top_z = numbers(TOP_Z, &s.take(8)?)?;
        check_len(TOP_Z, n_columns, top_z.len())?;
        if let Some(c) = (0..n_columns).find(|&c| top_z[c] <= bottom_z[c]) {
            return Err(invalid(
                TOP_Z,
                format!(
                    "column #{c} (i = {}, j = {}): top_z {} must exceed bottom_z {}",
                    c % n_x,
                    c / n_x,
                    top_z[c],
                    bottom_z[c]
                ),
            ));
        }

        let u = numbers(U, &s.take(9)?)?;
        check_len(U, n_vertices, u.len())?;
        let v = numbers(V, &s.take(10)?)?;
        check_len(V, n_vertices, v.len())?;
        let w = numbers(W, &s.take(11)?)?;
        check_len(W, n_vertices, w.len())?;

        Ok(Self {
            min_x,
            min_y,
            res_x,
            res_y,
            n_x,
            n_y,
            vsf,
            bottom_z,
            top_z,
            u,
            v,
            w,
            ignored_keys: s.ignored,
        })
    }

    /// Reads and parses a wind field file.
    ///
    /// # Errors
    ///
    /// [`WindFieldError::Io`] if the file cannot be read as UTF-8 text, otherwise as
    /// [`WindField::parse`].
    pub fn load(path: &Path) -> Result<Self, WindFieldError> {
        let text = std::fs::read_to_string(path).map_err(|source| WindFieldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text)
    }

    /// The shipped hemicyl field of RotorS (`data/wind_field_hemicyl.txt`, embedded at compile
    /// time): 201 x 2 x 41 vertices, x and y in [-2000, 2000] m, a 2-D flow (identical along y)
    /// over a ridge at x = 0, wind along +x.
    ///
    /// # Panics
    ///
    /// Never in practice: the embedded asset is parsed by a unit test.
    pub fn hemicyl() -> Self {
        Self::parse(HEMICYL_TEXT)
            .expect("the embedded wind_field_hemicyl.txt is a valid wind field")
    }

    /// Wind velocity (ENU, m/s) at world position `p` (ENU, m), interpolated exactly as RotorS
    /// does (see the module documentation), or `None` when `p` is outside the grid (the caller
    /// then uses RotorS's `wind_speed_mean * wind_direction`). Points with a NaN coordinate are
    /// outside. Allocation-free.
    pub fn velocity_at(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        if p.z.is_nan() {
            return None;
        }
        let (x_inf, x_sup) = axis_cell(p.x, self.min_x, self.res_x, self.n_x)?;
        let (y_inf, y_sup) = axis_cell(p.y, self.min_y, self.res_y, self.n_y)?;

        // Columns in RotorS order: vertices (2c, 2c + 1) share column c.
        let columns = [
            x_inf + y_inf * self.n_x,
            x_sup + y_inf * self.n_x,
            x_inf + y_sup * self.n_x,
            x_sup + y_sup * self.n_x,
        ];
        let mut f = [0.0_f64; 4];
        for (fc, &col) in f.iter_mut().zip(&columns) {
            let bottom = self.bottom_z[col];
            *fc = (p.z - bottom) / (self.top_z[col] - bottom);
        }
        let f_min = f[0].min(f[1]).min(f[2]).min(f[3]);
        let f_max = f[0].max(f[1]).max(f[2]).max(f[3]);
        if f_max < 0.0 || f_min > 1.0 {
            return None;
        }

        // Stage 1: along z in each column, between that column's own level heights.
        let n_xy = self.n_x * self.n_y;
        let mut along_z = [Vector3::zeros(); 4];
        for ((out, &col), &fc) in along_z.iter_mut().zip(&columns).zip(&f) {
            let (k0, k1) = self.levels(fc);
            let bottom = self.bottom_z[col];
            let span = self.top_z[col] - bottom;
            let z0 = span * self.vsf[k0] + bottom;
            let z1 = span * self.vsf[k1] + bottom;
            let v0 = self.velocity(col + k0 * n_xy);
            let v1 = self.velocity(col + k1 * n_xy);
            *out = lerp(p.z, z0, z1, v0, v1);
        }

        // Stage 2: along x, for the y_inf row and the y_sup row.
        let x0 = self.min_x + self.res_x * x_inf as f64;
        let x1 = self.min_x + self.res_x * x_sup as f64;
        let row_inf = lerp(p.x, x0, x1, along_z[0], along_z[1]);
        let row_sup = lerp(p.x, x0, x1, along_z[2], along_z[3]);

        // Stage 3: along y.
        let y0 = self.min_y + self.res_y * y_inf as f64;
        let y1 = self.min_y + self.res_y * y_sup as f64;
        Some(lerp(p.y, y0, y1, row_inf, row_sup))
    }

    /// The two levels RotorS interpolates between in a column with vertical factor `f`.
    #[inline]
    fn levels(&self, f: f64) -> (usize, usize) {
        let n_z = self.vsf.len();
        if f < 0.0 {
            (0, 1)
        } else if f >= 1.0 {
            (n_z - 2, n_z - 1)
        } else {
            // Number of factors <= f; with strictly increasing factors, k = below - 1 is the
            // unique k with vsf[k] <= f < vsf[k + 1], the one RotorS's linear search finds.
            let below = self.vsf.partition_point(|&s| s <= f);
            if below == 0 || below == n_z {
                // No bracketing pair: RotorS keeps its initial levels.
                (0, n_z - 1)
            } else {
                (below - 1, below)
            }
        }
    }

    /// The wind velocity stored at flat vertex index `idx`.
    #[inline]
    fn velocity(&self, idx: usize) -> Vector3<f64> {
        Vector3::new(self.u[idx], self.v[idx], self.w[idx])
    }

    /// Number of vertices along x.
    pub fn n_x(&self) -> usize {
        self.n_x
    }

    /// Number of vertices along y.
    pub fn n_y(&self) -> usize {
        self.n_y
    }

    /// Number of vertical levels (the length of `vertical_spacing_factors`).
    pub fn n_z(&self) -> usize {
        self.vsf.len()
    }

    /// x of the first vertex column (ENU, m).
    pub fn min_x(&self) -> f64 {
        self.min_x
    }

    /// y of the first vertex row (ENU, m).
    pub fn min_y(&self) -> f64 {
        self.min_y
    }

    /// Grid spacing along x (m).
    pub fn res_x(&self) -> f64 {
        self.res_x
    }

    /// Grid spacing along y (m).
    pub fn res_y(&self) -> f64 {
        self.res_y
    }

    /// Position (ENU, m) and wind velocity (ENU, m/s) of grid vertex (i, j, k).
    ///
    /// # Panics
    ///
    /// If `i >= n_x`, `j >= n_y` or `k >= n_z`.
    pub fn vertex(&self, i: usize, j: usize, k: usize) -> (Vector3<f64>, Vector3<f64>) {
        assert!(
            i < self.n_x && j < self.n_y && k < self.n_z(),
            "wind field vertex ({i}, {j}, {k}) out of range ({} x {} x {})",
            self.n_x,
            self.n_y,
            self.n_z()
        );
        let col = i + j * self.n_x;
        let bottom = self.bottom_z[col];
        let z = (self.top_z[col] - bottom) * self.vsf[k] + bottom;
        let position = Vector3::new(
            self.min_x + self.res_x * i as f64,
            self.min_y + self.res_y * j as f64,
            z,
        );
        (position, self.velocity(col + k * self.n_x * self.n_y))
    }

    /// Names (without the trailing `:`) of the unknown keys that were skipped, each once, in
    /// order of first appearance.
    pub fn ignored_keys(&self) -> &[String] {
        &self.ignored_keys
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys and values of a small synthetic field, as (key, values) pairs.
    type Spec = Vec<(&'static str, String)>;

    fn join(values: &[f64]) -> String {
        values
            .iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(" ")
    }

    fn render(spec: &Spec) -> String {
        spec.iter().map(|(k, v)| format!("{k}: \n{v}\n")).collect()
    }

    fn set(spec: &mut Spec, key: &str, value: &str) {
        let entry = spec
            .iter_mut()
            .find(|(k, _)| *k == key)
            .expect("key in spec");
        entry.1 = value.to_owned();
    }

    fn remove(spec: &mut Spec, key: &str) {
        spec.retain(|(k, _)| *k != key);
    }

    /// The hand-computed field of `interior_point_matches_hand_computation`.
    ///
    /// x in {10, 12, 14}, y in {-5, -1}, vsf = [0, 0.25, 1].
    /// Columns (index i + 3 j): bottom [0, 2, 4, 1, 3, 5], top [8, 6, 12, 9, 11, 7].
    /// u per level (index i + 3 j):
    ///   k = 0: [1, 4, 0, 2, 6, 1]
    ///   k = 1: [3, 2, 5, 8, 0, 4]
    ///   k = 2: [9, 7, 1, 5, 10, 3]
    /// v = 0.5 everywhere, w = -1, 0, 1 on levels 0, 1, 2.
    fn small_spec() -> Spec {
        let u = [
            1.0, 4.0, 0.0, 2.0, 6.0, 1.0, //
            3.0, 2.0, 5.0, 8.0, 0.0, 4.0, //
            9.0, 7.0, 1.0, 5.0, 10.0, 3.0,
        ];
        let v = [0.5; 18];
        let mut w = [0.0; 18];
        w[..6].fill(-1.0);
        w[12..].fill(1.0);
        vec![
            ("min_x", "10.0".into()),
            ("min_y", "-5.0".into()),
            ("n_x", "3".into()),
            ("n_y", "2".into()),
            ("res_x", "2.0".into()),
            ("res_y", "4.0".into()),
            ("vertical_spacing_factors", "0.0 0.25 1.0".into()),
            ("bottom_z", join(&[0.0, 2.0, 4.0, 1.0, 3.0, 5.0])),
            ("top_z", join(&[8.0, 6.0, 12.0, 9.0, 11.0, 7.0])),
            ("u", join(&u)),
            ("v", join(&v)),
            ("w", join(&w)),
        ]
    }

    fn small() -> WindField {
        WindField::parse(&render(&small_spec())).expect("small field parses")
    }

    fn assert_close(a: Vector3<f64>, b: Vector3<f64>, tol: f64, what: &str) {
        assert!(
            (a - b).amax() <= tol,
            "{what}: got {a:?}, expected {b:?} (tolerance {tol})"
        );
    }

    fn range(values: &[f64]) -> (f64, f64) {
        values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            })
    }

    // ---- 1. The shipped file ----

    #[test]
    fn hemicyl_parses_with_expected_shape_and_ranges() {
        let f = WindField::hemicyl();
        assert_eq!((f.n_x(), f.n_y(), f.n_z()), (201, 2, 41));
        assert_eq!(f.res_x(), 20.0);
        assert_eq!(f.res_y(), 4000.0);
        assert_eq!(f.min_x(), -2000.0);
        assert_eq!(f.min_y(), -2000.0);
        assert!(f.ignored_keys().is_empty());
        let (u_lo, u_hi) = range(&f.u);
        assert!(
            (u_lo - -0.767).abs() < 1e-9 && (u_hi - 10.168).abs() < 1e-9,
            "u range {u_lo}..{u_hi}"
        );
        assert!(f.v.iter().all(|&x| x == 0.0), "v must be all zero");
        let (w_lo, w_hi) = range(&f.w);
        assert!(
            (w_lo - -4.838).abs() < 1e-9 && (w_hi - 4.866).abs() < 1e-9,
            "w range {w_lo}..{w_hi}"
        );
        // load() reads the same file to the same field.
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/wind_field_hemicyl.txt");
        assert_eq!(WindField::load(&path).expect("load hemicyl"), f);
    }

    #[test]
    fn load_reports_io_error_with_path() {
        let path = Path::new("/nonexistent/dir/wind_field.txt");
        let err = WindField::load(path).expect_err("missing file");
        assert!(matches!(err, WindFieldError::Io { .. }), "{err:?}");
        assert!(
            err.to_string().contains("/nonexistent/dir/wind_field.txt"),
            "{err}"
        );
    }

    // ---- 2. Vertices ----

    #[test]
    fn lookup_at_every_hemicyl_vertex_returns_file_values() {
        let f = WindField::hemicyl();
        let (n_x, n_y, n_z) = (f.n_x(), f.n_y(), f.n_z());
        let mut checked = 0;
        for k in 0..n_z {
            for j in 0..n_y {
                for i in 0..n_x {
                    let (pos, vel) = f.vertex(i, j, k);
                    let idx = i + j * n_x + k * n_x * n_y;
                    // vertex() reports the file's values.
                    assert_eq!(vel, Vector3::new(f.u[idx], f.v[idx], f.w[idx]));
                    let got = f
                        .velocity_at(&pos)
                        .unwrap_or_else(|| panic!("vertex ({i}, {j}, {k}) at {pos:?} is outside"));
                    assert_close(got, vel, 1e-9, &format!("vertex ({i}, {j}, {k})"));
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 16_482);
        // Spot-check a boundary vertex against the text itself: i = n_x-1, j = n_y-1, k = n_z-1
        // is the last value of each array.
        let last = |key: &str| -> f64 {
            let line = HEMICYL_TEXT
                .lines()
                .skip_while(|l| l.trim() != format!("{key}:"))
                .nth(1)
                .expect("key line");
            line.split_whitespace()
                .last()
                .expect("value")
                .parse()
                .expect("number")
        };
        let (pos, _) = f.vertex(n_x - 1, n_y - 1, n_z - 1);
        assert_eq!(pos, Vector3::new(2000.0, 2000.0, last("top_z")));
        let got = f.velocity_at(&pos).expect("corner vertex inside");
        assert_close(
            got,
            Vector3::new(last("u"), last("v"), last("w")),
            1e-9,
            "corner",
        );
    }

    #[test]
    fn lookup_at_small_field_vertices_returns_values() {
        let f = small();
        for k in 0..3 {
            for j in 0..2 {
                for i in 0..3 {
                    let (pos, vel) = f.vertex(i, j, k);
                    let got = f.velocity_at(&pos).expect("vertex inside");
                    assert_close(got, vel, 1e-12, &format!("vertex ({i}, {j}, {k})"));
                }
            }
        }
    }

    // ---- 3. Between vertices ----

    #[test]
    fn interior_point_matches_hand_computation() {
        // p = (11, -4, 2.5): x_inf = floor(1/2) = 0, y_inf = floor(1/4) = 0.
        // Columns (RotorS order) and their factors f = (2.5 - bottom)/(top - bottom):
        //   c0 (0,0): 0..8  f = 0.3125 -> levels 1,2, heights 2, 8
        //        u: 3 + (9 - 3)/(8 - 2)*(2.5 - 2) = 3.5;    w: 0 + 1/6*0.5 = 1/12
        //   c1 (1,0): 2..6  f = 0.125  -> levels 0,1, heights 2, 3
        //        u: 4 + (2 - 4)/(3 - 2)*(0.5) = 3;          w: -1 + 1*0.5 = -0.5
        //   c2 (0,1): 1..9  f = 0.1875 -> levels 0,1, heights 1, 3
        //        u: 2 + (8 - 2)/2*(1.5) = 6.5;              w: -1 + 0.5*1.5 = -0.25
        //   c3 (1,1): 3..11 f = -0.0625 -> below: levels 0,1, heights 3, 5 (extrapolated)
        //        u: 6 + (0 - 6)/2*(-0.5) = 7.5;             w: -1 + 0.5*(-0.5) = -1.25
        // Along x (x0 = 10, x1 = 12, weight 0.5):
        //   row y_inf: u = 3.5 + (3 - 3.5)*0.5 = 3.25;      w = 1/12 + (-0.5 - 1/12)*0.5 = -5/24
        //   row y_sup: u = 6.5 + (7.5 - 6.5)*0.5 = 7.0;     w = (-0.25 - 1.25)/2 = -0.75
        // Along y (y0 = -5, y1 = -1, weight 0.25):
        //   u = 3.25 + (7 - 3.25)*0.25 = 4.1875;            w = -5/24 + (-0.75 + 5/24)*0.25 = -33/96
        // v = 0.5 everywhere.
        let f = small();
        let got = f
            .velocity_at(&Vector3::new(11.0, -4.0, 2.5))
            .expect("interior point inside");
        assert_close(
            got,
            Vector3::new(4.1875, 0.5, -33.0 / 96.0),
            1e-12,
            "interior point",
        );
    }

    /// A 4 x 3 x 4 field over uneven terrain whose vertex values are affine in position.
    fn affine_field() -> (WindField, impl Fn(&Vector3<f64>) -> Vector3<f64>) {
        let (n_x, n_y) = (4usize, 3usize);
        let vsf = [0.0, 0.1, 0.45, 1.0];
        let (min_x, min_y, res_x, res_y) = (-3.0, 7.0, 1.5, 2.5);
        let mut bottom = Vec::new();
        let mut top = Vec::new();
        for j in 0..n_y {
            for i in 0..n_x {
                let b = ((i * 7 + j * 3) % 5) as f64 - 1.0; // -1..3
                bottom.push(b);
                top.push(b + 4.0 + ((i + 2 * j) % 3) as f64 * 1.5); // span 4..7
            }
        }
        let affine = |p: &Vector3<f64>| {
            Vector3::new(
                0.3 + 1.2 * p.x - 0.7 * p.y + 0.25 * p.z,
                -1.0 - 0.4 * p.x + 0.9 * p.y - 0.6 * p.z,
                2.0 + 0.05 * p.x + 0.15 * p.y + 1.1 * p.z,
            )
        };
        let (mut u, mut v, mut w) = (Vec::new(), Vec::new(), Vec::new());
        for &s in &vsf {
            for j in 0..n_y {
                for i in 0..n_x {
                    let c = i + j * n_x;
                    let p = Vector3::new(
                        min_x + res_x * i as f64,
                        min_y + res_y * j as f64,
                        (top[c] - bottom[c]) * s + bottom[c],
                    );
                    let a = affine(&p);
                    u.push(a.x);
                    v.push(a.y);
                    w.push(a.z);
                }
            }
        }
        let spec: Spec = vec![
            ("min_x", format!("{min_x:?}")),
            ("min_y", format!("{min_y:?}")),
            ("n_x", n_x.to_string()),
            ("n_y", n_y.to_string()),
            ("res_x", format!("{res_x:?}")),
            ("res_y", format!("{res_y:?}")),
            ("vertical_spacing_factors", join(&vsf)),
            ("bottom_z", join(&bottom)),
            ("top_z", join(&top)),
            ("u", join(&u)),
            ("v", join(&v)),
            ("w", join(&w)),
        ];
        (
            WindField::parse(&render(&spec)).expect("affine field parses"),
            affine,
        )
    }

    #[test]
    fn affine_field_is_reproduced_everywhere_inside_including_extrapolation() {
        let (f, affine) = affine_field();
        let (mut inside, mut below, mut above) = (0, 0, 0);
        // Vertices span x in [-3, 1.5], y in [7, 12]; the last cells reach to x < 3, y < 14.5
        // (see the module doc). Sample a lattice that crosses all those edges.
        let (mut beyond_x, mut beyond_y) = (0, 0);
        for a in 0..=45 {
            for b in 0..=40 {
                for c in 0..=60 {
                    let p = Vector3::new(
                        -3.0 + 0.15 * a as f64,
                        7.0 + 0.25 * b as f64,
                        -2.0 + 0.2 * c as f64,
                    );
                    let Some(got) = f.velocity_at(&p) else {
                        continue;
                    };
                    inside += 1;
                    beyond_x += usize::from(p.x > 1.5);
                    beyond_y += usize::from(p.y > 12.0);
                    assert!(p.x < 3.0 && p.y < 14.5, "{p:?} must be outside");
                    assert_close(got, affine(&p), 1e-9, &format!("affine at {p:?}"));
                    // Classify: does any surrounding column extrapolate?
                    let fx = (((p.x - f.min_x) / f.res_x).floor() as usize).min(f.n_x - 2);
                    let fy = (((p.y - f.min_y) / f.res_y).floor() as usize).min(f.n_y - 2);
                    for (i, j) in [(fx, fy), (fx + 1, fy), (fx, fy + 1), (fx + 1, fy + 1)] {
                        let col = i + j * f.n_x;
                        let fc = (p.z - f.bottom_z[col]) / (f.top_z[col] - f.bottom_z[col]);
                        below += usize::from(fc < 0.0);
                        above += usize::from(fc > 1.0);
                    }
                }
            }
        }
        assert!(inside > 10_000, "only {inside} points inside");
        assert!(
            below > 100 && above > 100,
            "extrapolation not exercised: below {below}, above {above}"
        );
        assert!(
            beyond_x > 100 && beyond_y > 100,
            "edge cells: beyond x {beyond_x}, beyond y {beyond_y}"
        );

        // Two explicit extrapolation points in the cell x in [-3, -1.5], y in [7, 9.5]:
        // columns (0,0): -1..3, (1,0): 1..6.5, (0,1): 2..9, (1,1): -1..3.
        for (i, j) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (lo, _) = f.vertex(i, j, 0);
            let (hi, _) = f.vertex(i, j, 3);
            assert_eq!(
                (lo.z, hi.z),
                match (i, j) {
                    (0, 0) => (-1.0, 3.0),
                    (1, 0) => (1.0, 6.5),
                    (0, 1) => (2.0, 9.0),
                    _ => (-1.0, 3.0),
                },
                "terrain of column ({i}, {j})"
            );
        }
        // z = 0.5: below the lowest level of columns (1,0) and (0,1), inside (0,0) and (1,1).
        let p = Vector3::new(-2.4, 8.0, 0.5);
        assert_close(
            f.velocity_at(&p).expect("inside"),
            affine(&p),
            1e-9,
            "below some columns",
        );
        // z = 5.0: above the highest level of (0,0) and (1,1), inside (1,0) and (0,1).
        let p = Vector3::new(-2.0, 8.7, 5.0);
        assert_close(
            f.velocity_at(&p).expect("inside"),
            affine(&p),
            1e-9,
            "above some columns",
        );
    }

    #[test]
    fn vsf_not_spanning_zero_to_one_uses_rotors_fallback_levels() {
        // With vsf = [0.2, 0.5, 0.9], a factor in [0, 0.2) or [0.9, 1) has no bracketing pair and
        // RotorS interpolates between level 0 and the top level.
        let mut spec = small_spec();
        set(&mut spec, "vertical_spacing_factors", "0.2 0.5 0.9");
        set(&mut spec, "bottom_z", "0 0 0 0 0 0");
        set(&mut spec, "top_z", "10 10 10 10 10 10");
        let f = WindField::parse(&render(&spec)).expect("parses");
        // Flat terrain, so every column has f = z / 10. At a vertex (x = 10, y = -5) only
        // column (0,0) counts: u = 1 at z = 2 (level 0) and u = 9 at z = 9 (level 2).
        let at = |z: f64| {
            f.velocity_at(&Vector3::new(10.0, -5.0, z))
                .expect("inside")
                .x
        };
        // z = 1 (f = 0.1): levels (0, 2): 1 + (9 - 1)/(9 - 2)*(1 - 2) = 1 - 8/7.
        assert!((at(1.0) - (1.0 - 8.0 / 7.0)).abs() < 1e-12);
        // z = 9.5 (f = 0.95): levels (0, 2): 1 + 8/7*7.5.
        assert!((at(9.5) - (1.0 + 8.0 / 7.0 * 7.5)).abs() < 1e-12);
        // z = 3.5 (f = 0.35): levels (0, 1): u 1 at z 2, 3 at z 5: 1 + 2/3*1.5 = 2.
        assert!((at(3.5) - 2.0).abs() < 1e-12);
    }

    // ---- 4. Outside ----

    #[test]
    fn points_outside_the_grid_give_none() {
        let f = WindField::hemicyl();
        let z = 10.0; // 10 m above flat ground at both x edges
        // Edges themselves are inside.
        assert!(f.velocity_at(&Vector3::new(-2000.0, 0.0, z)).is_some());
        assert!(f.velocity_at(&Vector3::new(2000.0, 0.0, z)).is_some());
        assert!(f.velocity_at(&Vector3::new(0.0, 2000.0, 300.0)).is_some());
        assert!(f.velocity_at(&Vector3::new(0.0, -2000.0, 300.0)).is_some());
        // Left of min_x, within one cell and far.
        assert!(f.velocity_at(&Vector3::new(-2000.5, 0.0, z)).is_none());
        assert!(f.velocity_at(&Vector3::new(-2019.0, 0.0, z)).is_none());
        assert!(f.velocity_at(&Vector3::new(-1e6, 0.0, z)).is_none());
        // Beyond max x: RotorS's last cell reaches one cell (20 m) past the last vertex.
        assert!(f.velocity_at(&Vector3::new(2000.01, 0.0, z)).is_some());
        assert!(f.velocity_at(&Vector3::new(2019.99, 0.0, z)).is_some());
        assert!(f.velocity_at(&Vector3::new(2020.0, 0.0, z)).is_none());
        assert!(f.velocity_at(&Vector3::new(2025.0, 0.0, z)).is_none());
        // Beyond max y (again one cell, 4000 m, of extrapolation) and below min y.
        assert!(f.velocity_at(&Vector3::new(0.0, 5999.0, 300.0)).is_some());
        assert!(f.velocity_at(&Vector3::new(0.0, 6000.0, 300.0)).is_none());
        assert!(f.velocity_at(&Vector3::new(0.0, 1e5, 300.0)).is_none());
        assert!(f.velocity_at(&Vector3::new(0.0, -2000.1, 300.0)).is_none());
        // Far above every column (top_z = 808.74 everywhere): min f > 1.
        assert!(f.velocity_at(&Vector3::new(300.0, 0.0, 808.74)).is_some());
        assert!(f.velocity_at(&Vector3::new(300.0, 0.0, 900.0)).is_none());
        assert!(f.velocity_at(&Vector3::new(0.0, 0.0, 5000.0)).is_none());
        // Below every column: max f < 0.
        assert!(f.velocity_at(&Vector3::new(300.0, 0.0, -0.5)).is_none());
        assert!(f.velocity_at(&Vector3::new(0.0, 0.0, 150.0)).is_none()); // inside the ridge
        // Not a number.
        assert!(f.velocity_at(&Vector3::new(f64::NAN, 0.0, z)).is_none());
        assert!(f.velocity_at(&Vector3::new(0.0, f64::NAN, z)).is_none());
        assert!(f.velocity_at(&Vector3::new(300.0, 0.0, f64::NAN)).is_none());
        assert!(
            f.velocity_at(&Vector3::new(f64::INFINITY, 0.0, z))
                .is_none()
        );
    }

    #[test]
    fn small_field_outside_cases() {
        let f = small();
        // The small field's columns on x in [10, 12], y in [-5, -1] start at z 0..3, end at 8..11.
        assert!(f.velocity_at(&Vector3::new(11.0, -4.0, -0.1)).is_none()); // below all
        assert!(f.velocity_at(&Vector3::new(11.0, -4.0, 11.5)).is_none()); // above all
        assert!(f.velocity_at(&Vector3::new(11.0, -4.0, 10.0)).is_some()); // above some only
        assert!(f.velocity_at(&Vector3::new(9.99, -4.0, 4.0)).is_none());
        // Vertices end at x = 14, y = -1; the last cells reach to x < 16, y < 3.
        assert!(f.velocity_at(&Vector3::new(15.9, -4.0, 6.0)).is_some());
        assert!(f.velocity_at(&Vector3::new(16.0, -4.0, 6.0)).is_none());
        assert!(f.velocity_at(&Vector3::new(11.0, 2.9, 4.0)).is_some());
        assert!(f.velocity_at(&Vector3::new(11.0, 3.0, 4.0)).is_none());
        assert!(f.velocity_at(&Vector3::new(11.0, -5.01, 4.0)).is_none());
    }

    // ---- 5. Errors ----

    fn parse_err(spec: &Spec) -> WindFieldError {
        WindField::parse(&render(spec)).expect_err("must fail")
    }

    #[test]
    fn missing_key_is_reported() {
        for key in KEYS {
            let mut spec = small_spec();
            remove(&mut spec, key);
            let err = parse_err(&spec);
            assert!(
                matches!(err, WindFieldError::MissingKey { key: k } if k == key),
                "{err:?}"
            );
            assert!(err.to_string().contains(&format!("`{key}`")), "{err}");
        }
    }

    #[test]
    fn truncated_u_is_wrong_length() {
        let text = render(&small_spec());
        // Cut the file in the middle of the `u` line: u has 9 of 18 values, v and w are gone.
        let u_line = text.find("\nu: \n").expect("u key") + 5;
        let cut = u_line
            + text[u_line..]
                .match_indices(' ')
                .nth(8)
                .expect("9 values")
                .0;
        let err = WindField::parse(&text[..cut]).expect_err("truncated");
        assert!(
            matches!(&err, WindFieldError::WrongLength { key, expected: 18, found: 9 } if key == "u"),
            "{err:?}"
        );
        assert!(err.to_string().contains("`u`"), "{err}");
        // The hemicyl file truncated in its last line (at a space) fails on `w`.
        let cut = HEMICYL_TEXT[..HEMICYL_TEXT.len() - 100]
            .rfind(' ')
            .expect("space");
        let err = WindField::parse(&HEMICYL_TEXT[..cut]).expect_err("truncated");
        assert!(
            matches!(&err, WindFieldError::WrongLength { key, .. } if key == "w"),
            "{err:?}"
        );
        // Cut right after a key: the following keys are missing.
        let cut = text.find("top_z:").expect("top_z");
        let err = WindField::parse(&text[..cut]).expect_err("truncated");
        assert!(
            matches!(err, WindFieldError::MissingKey { key: "top_z" }),
            "{err:?}"
        );
    }

    #[test]
    fn bad_number_names_key_and_index() {
        let mut spec = small_spec();
        set(&mut spec, "top_z", "8 6 12 nine 11 7");
        let err = parse_err(&spec);
        assert!(
            matches!(&err, WindFieldError::BadNumber { key, index: 3, token } if key == "top_z" && token == "nine"),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains("`top_z`") && msg.contains("#3") && msg.contains("nine"),
            "{msg}"
        );
        // Non-finite numbers are rejected too.
        for bad in ["inf", "NaN", "-infinity", "1e999"] {
            let mut spec = small_spec();
            set(&mut spec, "min_y", bad);
            let err = parse_err(&spec);
            assert!(
                matches!(&err, WindFieldError::BadNumber { key, index: 0, .. } if key == "min_y"),
                "{bad}: {err:?}"
            );
        }
    }

    #[test]
    fn bad_counts_and_resolutions_are_invalid() {
        for (key, value) in [
            ("n_x", "1"),
            ("n_x", "0"),
            ("n_x", "2.5"),
            ("n_y", "-3"),
            ("n_y", "two"),
            ("res_x", "0"),
            ("res_y", "-4"),
        ] {
            let mut spec = small_spec();
            set(&mut spec, key, value);
            let err = parse_err(&spec);
            assert!(
                matches!(&err, WindFieldError::Invalid { key: k, .. } if k == key),
                "{key} = {value}: {err:?}"
            );
            assert!(err.to_string().contains(&format!("`{key}`")), "{err}");
        }
        // A scalar with two values.
        let mut spec = small_spec();
        set(&mut spec, "min_x", "1 2");
        let err = parse_err(&spec);
        assert!(
            matches!(&err, WindFieldError::WrongLength { key, expected: 1, found: 2 } if key == "min_x"),
            "{err:?}"
        );
    }

    #[test]
    fn non_increasing_vsf_is_invalid() {
        for value in ["0.0 0.5 0.5", "0.0 0.6 0.4", "0.0"] {
            let mut spec = small_spec();
            set(&mut spec, "vertical_spacing_factors", value);
            let err = parse_err(&spec);
            assert!(
                matches!(&err, WindFieldError::Invalid { key, .. } if key == "vertical_spacing_factors"),
                "{value}: {err:?}"
            );
            assert!(
                err.to_string().contains("`vertical_spacing_factors`"),
                "{err}"
            );
        }
    }

    #[test]
    fn top_not_above_bottom_is_invalid() {
        for value in ["8 6 12 9 3 7", "8 6 12 9 2 7"] {
            let mut spec = small_spec();
            set(&mut spec, "top_z", value);
            let err = parse_err(&spec);
            assert!(
                matches!(&err, WindFieldError::Invalid { key, .. } if key == "top_z"),
                "{err:?}"
            );
            let msg = err.to_string();
            assert!(
                msg.contains("`top_z`") && msg.contains("column #4"),
                "{msg}"
            );
        }
        // bottom_z of the wrong length.
        let mut spec = small_spec();
        set(&mut spec, "bottom_z", "0 2 4 1 3");
        let err = parse_err(&spec);
        assert!(
            matches!(&err, WindFieldError::WrongLength { key, expected: 6, found: 5 } if key == "bottom_z"),
            "{err:?}"
        );
    }

    #[test]
    fn duplicate_and_stray_tokens_are_errors() {
        let text = render(&small_spec());
        let err = WindField::parse(&format!("{text}n_x: \n3\n")).expect_err("duplicate");
        assert!(
            matches!(&err, WindFieldError::DuplicateKey { key } if key == "n_x"),
            "{err:?}"
        );
        assert!(err.to_string().contains("`n_x`"), "{err}");
        let err = WindField::parse(&format!("42\n{text}")).expect_err("stray value");
        assert!(matches!(&err, WindFieldError::Invalid { .. }), "{err:?}");
        assert!(err.to_string().contains("42"), "{err}");
    }

    #[test]
    fn unknown_keys_are_skipped_and_listed() {
        let mut text = String::from("comment: \nmade by hand 1 2 3\n");
        text.push_str(&render(&small_spec()));
        text.push_str("max_z: \n99.0\ncomment: \nagain\n");
        let f = WindField::parse(&text).expect("parses despite unknown keys");
        assert_eq!(f.ignored_keys(), ["comment".to_owned(), "max_z".to_owned()]);
        // The data is the same as without the unknown keys.
        let plain = small();
        assert_eq!(f.n_x(), plain.n_x());
        assert_eq!(
            f.velocity_at(&Vector3::new(11.0, -4.0, 2.5)),
            plain.velocity_at(&Vector3::new(11.0, -4.0, 2.5))
        );
        assert!(plain.ignored_keys().is_empty());
    }

    // ---- 6. The hemicyl lee ----

    #[test]
    fn hemicyl_lee_matches_documented_ranges() {
        let f = WindField::hemicyl();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for a in 0..=120 {
            for b in 0..=36 {
                let p = Vector3::new(200.0 + a as f64, 0.0, 2.0 + 0.5 * b as f64);
                let vel = f.velocity_at(&p).expect("lee point inside");
                lo = lo.min(vel.x);
                hi = hi.max(vel.x);
                assert_eq!(vel.y, 0.0);
            }
        }
        assert!(lo >= -0.8 && hi <= 3.3, "lee u range {lo}..{hi}");
        // The lee does reach both ends of the documented range (about -0.6 and 3.1).
        assert!(lo < -0.4 && hi > 2.9, "lee u range {lo}..{hi}");
        let at = f
            .velocity_at(&Vector3::new(300.0, 0.0, 10.0))
            .expect("inside");
        assert!(at.x > 0.0, "u at (300, 0, 10) = {}", at.x);
    }
}
