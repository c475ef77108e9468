//! Rig descriptions with a `[real]` section for the Modbus tests (shared by the hardware tests,
//! the bench and the daemon's integration tests, which include this file by path).

use biax_rig::description::BRAUNSCHWEIG_TOML;

/// The built-in description plus a `[real]` section: `plate_links` in PlateId::ALL order,
/// the amplifiers on `cell_link`.
pub fn real_rig_toml(
    links: &str,
    plate_links: [&str; 4],
    cell_link: &str,
    drive_map: &str,
    timeout_ms: u64,
) -> String {
    let mut s = format!("{BRAUNSCHWEIG_TOML}\n[real]\ntimeout_ms = {timeout_ms}\n{links}\n");
    for (i, plate) in ["x_minus", "x_plus", "y_minus", "y_plus"]
        .iter()
        .enumerate()
    {
        s += &format!(
            "[real.plates.{plate}]\nlink = \"{}\"\nunit = {}\ndrive_map = \"{drive_map}\"\n",
            plate_links[i],
            i + 1
        );
    }
    for (i, cell) in ["lc1", "lc2", "lc3"].iter().enumerate() {
        s += &format!(
            "[real.load_cells.{cell}]\nlink = \"{cell_link}\"\nunit = {}\namplifier_map = \"generic_5ch\"\n",
            11 + i
        );
    }
    s
}
