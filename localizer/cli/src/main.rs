//! `localizer`: decode camera frames into robot configurations, draw printable markers,
//! calibrate a camera, render test frames. See `localizer --help`.

use clap::Parser;

fn main() {
    let cli = localizer_cli::Cli::parse();
    if let Err(error) = localizer_cli::run(cli) {
        eprintln!("localizer: {error:#}");
        std::process::exit(2);
    }
}
