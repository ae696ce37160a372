//! Which machine the firmware runs on, and its clocks.
//!
//! QEMU 7.2's netduinoplus2 does not model the RCC: every ready bit reads 0, and a HAL's clock
//! set-up hangs waiting for one. On silicon HSI is running and HSIRDY reads 1 right after reset.
//! So a bounded wait for HSIRDY tells the two apart, and every other wait here is bounded too.

use stm32f4::stm32f405 as pac;

/// Where the firmware runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Platform {
    /// The board wired to a person: the lab circuit behind the timers.
    Silicon,
    /// QEMU's netduinoplus2: the virtual subject stands in for the person and the circuit.
    Qemu,
}

/// Bus clocks, Hz.
#[derive(Debug, Clone, Copy)]
pub struct Clocks {
    /// The core clock: SysTick counts it.
    pub sysclk_hz: u32,
    /// APB1 (USART2, TIM2-5).
    pub pclk1_hz: u32,
    /// APB2 (USART1, TIM1).
    pub pclk2_hz: u32,
}

impl Clocks {
    /// What APB1's timers count: twice the bus clock when APB1 is divided (RM0090 6.2).
    pub fn apb1_timer_hz(&self) -> u32 {
        if self.pclk1_hz == self.sysclk_hz {
            self.pclk1_hz
        } else {
            2 * self.pclk1_hz
        }
    }

    /// What APB2's timers count.
    pub fn apb2_timer_hz(&self) -> u32 {
        if self.pclk2_hz == self.sysclk_hz {
            self.pclk2_hz
        } else {
            2 * self.pclk2_hz
        }
    }
}

/// 168 MHz from the PLL: the clocks QEMU's SysTick counts at whatever RCC says.
const PLL_CLOCKS: Clocks = Clocks {
    sysclk_hz: 168_000_000,
    pclk1_hz: 42_000_000,
    pclk2_hz: 84_000_000,
};

/// The reset clocks: HSI 16 MHz, no dividers.
const HSI_CLOCKS: Clocks = Clocks {
    sysclk_hz: 16_000_000,
    pclk1_hz: 16_000_000,
    pclk2_hz: 16_000_000,
};

/// The main PLL's dividers (RM0090 6.3.2); P is always 2.
#[derive(Debug, Clone, Copy)]
pub struct PllDividers {
    /// Input divider, 2..=63: the VCO input must be 1-2 MHz.
    pub m: u8,
    /// VCO multiplier, 50..=432: the VCO output must be 100-432 MHz.
    pub n: u16,
    /// USB/SDIO divider, 2..=15.
    pub q: u8,
}

/// Polls of a ready bit before giving up: HSI and the PLL are ready within ~100 us on silicon,
/// far below this many register reads at 16 MHz.
const READY_POLLS: u32 = 100_000;

fn wait(mut ready: impl FnMut() -> bool) -> bool {
    (0..READY_POLLS).any(|_| ready())
}

/// Tells silicon from QEMU by HSIRDY.
pub fn detect(rcc: &pac::RCC) -> Platform {
    if wait(|| rcc.cr().read().hsirdy().bit_is_set()) {
        Platform::Silicon
    } else {
        Platform::Qemu
    }
}

/// Sets the clocks for `platform`: on silicon HSI -> PLL 168 MHz (APB1 42, APB2 84), falling back
/// to HSI 16 MHz if the PLL does not lock; under QEMU nothing is written (the model ignores RCC).
pub fn clocks(platform: Platform, rcc: &pac::RCC, flash: &pac::FLASH) -> Clocks {
    if platform == Platform::Qemu {
        return PLL_CLOCKS;
    }
    // 5 wait states for 168 MHz at 3.3 V (RM0090 table 10), caches and prefetch on.
    flash.acr().modify(|_, w| {
        w.latency()
            .ws5()
            .prften()
            .set_bit()
            .icen()
            .set_bit()
            .dcen()
            .set_bit()
    });
    // HSI 16 MHz / M 16 = 1 MHz; * N 336 = 336 MHz VCO; / P 2 = 168 MHz; / Q 7 = 48 MHz (USB).
    crate::privileged::set_pll(
        rcc,
        PllDividers {
            m: 16,
            n: 336,
            q: 7,
        },
    );
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    if !wait(|| rcc.cr().read().pllrdy().bit_is_set()) {
        flash.acr().modify(|_, w| w.latency().ws0());
        return HSI_CLOCKS;
    }
    rcc.cfgr()
        .modify(|_, w| w.hpre().div1().ppre1().div4().ppre2().div2().sw().pll());
    if wait(|| rcc.cfgr().read().sws().is_pll()) {
        PLL_CLOCKS
    } else {
        rcc.cfgr().modify(|_, w| w.sw().hsi());
        HSI_CLOCKS
    }
}
