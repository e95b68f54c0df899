//! Colours shared by what semloc draws: one per class (Tableau 10, cycling
//! beyond ten classes), the same in the viewer, the plots and the
//! simulator's synthetic camera images; and one per run of a map built from
//! several recordings (the ground truth's green first).

/// The colour of class `class`, RGBA.
pub fn class_color(class: usize) -> [u8; 4] {
    const T10: [[u8; 3]; 10] = [
        [255, 127, 14],
        [148, 103, 189],
        [23, 190, 207],
        [227, 119, 194],
        [188, 189, 34],
        [140, 86, 75],
        [31, 119, 180],
        [214, 39, 40],
        [44, 160, 44],
        [127, 127, 127],
    ];
    let [r, g, b] = T10[class % T10.len()];
    [r, g, b, 255]
}

/// The colour of run `run` of a map built from several recordings, RGBA:
/// the ground truth's green for the first (a single run looks as before),
/// then dark shades apart from the class colours (cycling beyond six).
pub fn run_color(run: usize) -> [u8; 4] {
    const RUNS: [[u8; 3]; 6] =
        [[30, 190, 80], [20, 60, 160], [170, 60, 0], [90, 20, 110], [0, 110, 110], [120, 120, 0]];
    let [r, g, b] = RUNS[run % RUNS.len()];
    [r, g, b, 255]
}
