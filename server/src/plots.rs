//! Plots as SVG (plotters), inline in reports and written beside runs:
//! forces over time with a legend that fits, and scatter plots over a
//! shaded region. Every axis carries its unit.

use plotters::prelude::*;

/// One line of a time plot: (s, N) points.
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub width: u32,
    /// Drawn faint (a raw series under its average).
    pub faint: bool,
}

fn plotting<E: std::fmt::Debug>(e: E) -> String {
    format!("cannot draw the plot: {e:?}")
}

/// `lines` as force (N) over time (s), `title` above, the legend in the
/// upper left; `size` in px.
pub fn force_over_time(title: &str, lines: &[Line], size: (u32, u32)) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(plotting)?;
        let (mut t_max, mut f_max) = (1e-3, 0.1);
        for (t, f) in lines.iter().flat_map(|l| l.points.iter()) {
            t_max = f64::max(t_max, *t);
            f_max = f64::max(f_max, *f);
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..t_max, 0.0..1.1 * f_max)
            .map_err(plotting)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("force (N)")
            .draw()
            .map_err(plotting)?;
        for line in lines {
            let color = if line.faint {
                line.color.mix(0.45)
            } else {
                line.color.mix(1.0)
            };
            let style = color.stroke_width(line.width);
            chart
                .draw_series(LineSeries::new(line.points.iter().copied(), style))
                .map_err(plotting)?
                .label(line.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(plotting)?;
        root.present().map_err(plotting)?;
    }
    Ok(svg)
}

/// A scatter of `points` over the shaded rectangle `region` ((x0, y0),
/// (x1, y1)), axes `x_desc` and `y_desc`.
pub struct Scatter<'a> {
    pub title: &'a str,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    pub points: &'a [(f64, f64)],
    pub points_label: &'a str,
    pub region: ((f64, f64), (f64, f64)),
    pub region_label: &'a str,
}

pub fn scatter_over_region(s: &Scatter, size: (u32, u32)) -> Result<String, String> {
    let ((x0, y0), (x1, y1)) = s.region;
    let x_hi = s.points.iter().map(|p| p.0).fold(x1, f64::max) * 1.1;
    let y_lo = s.points.iter().map(|p| p.1).fold(y0, f64::min) * 1.1;
    let y_hi = s.points.iter().map(|p| p.1).fold(y1, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(plotting)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(s.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..x_hi, y_lo..y_hi)
            .map_err(plotting)?;
        chart
            .configure_mesh()
            .x_desc(s.x_desc)
            .y_desc(s.y_desc)
            .draw()
            .map_err(plotting)?;
        let green = RGBColor(60, 170, 90);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x1, y1)],
                green.mix(0.18).filled(),
            )))
            .map_err(plotting)?
            .label(s.region_label)
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 16, y + 5)], green.mix(0.4).filled())
            });
        let red = RGBColor(200, 60, 60);
        chart
            .draw_series(
                s.points
                    .iter()
                    .map(|&p| Circle::new(p, 2, red.mix(0.5).filled())),
            )
            .map_err(plotting)?
            .label(s.points_label)
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, red.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plotting)?;
        root.present().map_err(plotting)?;
    }
    Ok(svg)
}
