//! glibc's `sincos` (glibc 2.36, `sysdeps/ieee754/dbl-64/s_sincos.c` as its x86-64 build
//! compiles it with fused multiply-adds, `__sincos_fma`) written out in Rust, operation for
//! operation, so that it inlines and needs no call: the same numbers as the platform's
//! libm on the machines every published result was made on, and the same numbers on every
//! other x86-64 with FMA, whatever its libm.
//!
//! The algorithm (Ziv's, as glibc 2.28 and later keep it): `|x|` is split at the nearest
//! multiple `k/128` of 1/128 and `sin`, `cos` of `k/128` are read from a table as sums of
//! two doubles; the rest `r`, `|r| ≤ 1/256`, goes through short polynomials and the
//! addition theorems. For `|x| < 0.126` the sine is a Taylor polynomial instead. Angles in
//! `[0.855469, 2.426265)` are first reflected about π/2 (`π/2 − |x|` in two parts), larger
//! ones reduced by multiples of π/2 in four parts; beyond `|x| ≥ 105414350` and for
//! non-finite `x` it is libm's own. Each fused multiply-add below stands where the
//! compiled glibc has one (read off its disassembly); every other operation is a plain
//! IEEE one, in glibc's order.
//!
//! The table's entries are the nearest doubles to `sin(k/128)` and `cos(k/128)` and the
//! nearest doubles to their rests (computed to 80 digits, `scripts/sincos_table.py`).
//! glibc's own rests differ from these in 18 of the 220 by a few units of their last
//! place (about 2^-117 absolutely): a result could differ only where its exact value lies
//! within about 2^-110 of a rounding boundary (how often that was seen:
//! `docs/notes/speed.md`).

/// The number whose bits are `b`.
const fn h(b: u64) -> f64 {
    f64::from_bits(b)
}

/// 1.5 · 2^45: `BIG + |x|` rounds `|x|` to a multiple of 1/128, `k` in its low bits.
const BIG: f64 = h(0x42c8_0000_0000_0000);
/// π/2 as the sum of two doubles.
const HP0: f64 = h(0x3ff9_21fb_5444_2d18);
const HP1: f64 = h(0x3c91_a626_3314_5c07);
/// The sine's polynomial on `|r| ≤ 1/256`: `r + r³ (SN3 + r² SN5)`.
const SN3: f64 = h(0xbfc5_5555_5555_5515);
const SN5: f64 = h(0x3f81_1110_e829_872f);
/// The cosine's: `1 − r² (CS2 + r² (CS4 + r² CS6))`.
const CS2: f64 = 0.5;
const CS4: f64 = h(0xbfa5_5555_5555_5535);
const CS6: f64 = h(0x3f56_c16b_edd9_e239);
/// The sine's Taylor polynomial for `|x| < 0.126`: `x + x³ (S1 + x² (S2 + … x² S5))`.
const S1: f64 = h(0xbfc5_5555_5555_5555);
const S2: f64 = h(0x3f81_1111_1111_0ece);
const S3: f64 = h(0xbf2a_01a0_19db_08b8);
const S4: f64 = h(0x3ec7_1de2_7b9a_7ed9);
const S5: f64 = h(0xbe5a_ddff_c2fc_df59);
/// Reduction by π/2: 1.5 · 2^52 (rounds to an integer), 2/π, and π/2 in four parts.
const TOINT: f64 = h(0x4338_0000_0000_0000);
const HPINV: f64 = h(0x3fe4_5f30_6dc9_c883);
const MP1: f64 = h(0x3ff9_21fb_5800_0000);
const MP2: f64 = h(0xbe4d_de97_3c00_0000);
const PP3: f64 = h(0xbc8c_b3b3_9800_0000);
const PP4: f64 = h(0xbacd_747f_23e3_2ed7);

/// `[sin, rest of sin, cos, rest of cos]` of `k/128`, `k = 0..110`.
#[rustfmt::skip]
static TABLE: [[f64; 4]; 110] = [
    [h(0x0000000000000000), h(0x0000000000000000), h(0x3ff0000000000000), h(0x0000000000000000)],
    [h(0x3f7fffeaaaaeeeef), h(0xbc1e45e2ec67b77c), h(0x3fefffc000155552), h(0x3c8f4a01a0196dae)],
    [h(0x3f8fffaaaaeeeed5), h(0xbc02ab639a9f0776), h(0x3fefff000155549f), h(0x3c828a28a03a5ef3)],
    [h(0x3f97ff7001033255), h(0x3bfefe2b51527336), h(0x3feffdc006bff7e6), h(0x3c8ae6dae86977bd)],
    [h(0x3f9ffeaaaeeee86f), h(0xbc3cd406fb224ae2), h(0x3feffc00155527d3), h(0xbc83b54492d89b5b)],
    [h(0x3fa3feb2b12d45d5), h(0x3c34ec54203d1c11), h(0x3feff9c03414a7ba), h(0x3c6991f4be6c59bf)],
    [h(0x3fa7fdc01032fba9), h(0xbc4599bdf46e997a), h(0x3feff7006bfdf99f), h(0xbc78b3b560648d5f)],
    [h(0x3fabfc6d78586dac), h(0x3c18e4fd03dbf236), h(0x3feff3c0c8103a31), h(0x3c74856dbddc0e66)],
    [h(0x3faffaaaeeed4edb), h(0xbc42d16d32684b69), h(0x3feff0015549f4d3), h(0x3c8328387b99426f)],
    [h(0x3fb1fc343d808bef), h(0xbc5f3d32e6f3be4f), h(0x3fefebc222a8ef9f), h(0x3c57934934f54c77)],
    [h(0x3fb3facb12d1755b), h(0xbc5921915299468b), h(0x3fefe7034129ef6f), h(0xbc6cbf4337c96f97)],
    [h(0x3fb5f911fd10b737), h(0xbc50184f02be9102), h(0x3fefe1c4c3c873eb), h(0xbc35a9c9057c4a02)],
    [h(0x3fb7f701032550e4), h(0x3c3afc2d1800501a), h(0x3fefdc06bf7e6b9b), h(0x3c831902b535f8db)],
    [h(0x3fb9f4902d55d1f9), h(0x3c52696d7eac1dc1), h(0x3fefd5c94b43e000), h(0xbc62e768cb4f92f9)],
    [h(0x3fbbf1b78568391d), h(0x3c5e91841dea4cc8), h(0x3fefcf0c800e99b1), h(0x3c6ea3d786d186ac)],
    [h(0x3fbdee6f16c1cce6), h(0xbc450f8e2fb71673), h(0x3fefc7d078d1bc88), h(0x3c8075d2447db685)],
    [h(0x3fbfeaaeee86ee36), h(0xbc4afcb2bcc6f03b), h(0x3fefc015527d5bd3), h(0x3c8b68f35094efb8)],
    [h(0x3fc0f3378ddd71d1), h(0x3c6d8468724f0f9e), h(0x3fefb7db2bfe0695), h(0x3c821dadf4f65ab1)],
    [h(0x3fc1f0d3d7afceaf), h(0xbc66ef95099769a5), h(0x3fefaf22263c4bd3), h(0xbc552ace133a2769)],
    [h(0x3fc2ee285e4ab88f), h(0xbc6e4d0f05dee058), h(0x3fefa5ea641c36f2), h(0x3c404da6ed17cc7c)],
    [h(0x3fc3eb312c5d66cb), h(0x3c647d666b66cb91), h(0x3fef9c340a7cc428), h(0x3c8c5b6b063b7462)],
    [h(0x3fc4e7ea4dc5f27b), h(0x3c5949db2ac072fc), h(0x3fef91ff40374d01), h(0xbc67d03f4d3a9e4c)],
    [h(0x3fc5e44fcfa126f3), h(0xbc66f443063f89b6), h(0x3fef874c2e1eecf6), h(0xbc8c6514e1332b16)],
    [h(0x3fc6e05dc05a4d4c), h(0xbbd32c5c8b81c919), h(0x3fef7c1afeffde24), h(0xbc78f55bc47540b1)],
    [h(0x3fc7dc102fbaf2b5), h(0x3c45ab50e23c97c3), h(0x3fef706bdf9ece1c), h(0xbc8698c80c36dcb4)],
    [h(0x3fc8d7632efaa944), h(0xbc620fa262cbb953), h(0x3fef643efeb82acd), h(0x3c76b00ac1fe28ac)],
    [h(0x3fc9d252d0cec312), h(0x3c59c43d80b1137d), h(0x3fef57948cff6797), h(0x3c6e3a0d3e03b1d4)],
    [h(0x3fcaccdb297a0765), h(0xbc59883b57d6cdea), h(0x3fef4a6cbd1e3a79), h(0x3c813df0edaebb57)],
    [h(0x3fcbc6f84edc6199), h(0x3c69c1a56a7b0cab), h(0x3fef3cc7c3b3d16e), h(0xbc621a3ad28a3494)],
    [h(0x3fccc0a6588289a3), h(0xbc6868d09bc87c6b), h(0x3fef2ea5d753ffed), h(0x3c8cc4215f56d583)],
    [h(0x3fcdb9e15fb5a5d0), h(0xbc632e20d6cc6fc2), h(0x3fef20073086649f), h(0x3c7b940416c1984b)],
    [h(0x3fceb2a57f8ae5a3), h(0xbc60be06af572ceb), h(0x3fef10ec09c5873b), h(0x3c8d9072762c1283)],
    [h(0x3fcfaaeed4f31577), h(0xbc615d88508e32b8), h(0x3fef01549f7deea1), h(0x3c8d3c1e99e5cafd)],
    [h(0x3fd0515cbf65155c), h(0xbc79b8c29dfd8ec7), h(0x3feef141300d2f26), h(0xbc82aa1b08ded372)],
    [h(0x3fd0cd00cef36436), h(0xbc79fb0a0c93e2b4), h(0x3feee0b1fbc0f11c), h(0xbc4bfd2380bbc3b1)],
    [h(0x3fd14861aa94ddeb), h(0xbc6be881b5b615a4), h(0x3feecfa744d5efa1), h(0xbc556d0a4af541d0)],
    [h(0x3fd1c37d64c6b876), h(0x3c746076fe0dcff4), h(0x3feebe214f76efa8), h(0xbc802f9f12ba543e)],
    [h(0x3fd23e52111aaf36), h(0xbc74f080334eff18), h(0x3feeac2061bbaf4f), h(0x3c62c1d53e94658d)],
    [h(0x3fd2b8ddc43eb49f), h(0x3c61553899f2d807), h(0x3fee99a4c3a7cd83), h(0xbc82264b1bc53ce8)],
    [h(0x3fd3331e94049f87), h(0x3c7e0cb6b40c302c), h(0x3fee86aebf29a9ed), h(0x3c89397afdbb58a7)],
    [h(0x3fd3ad129769d3d8), h(0x3c003d550487839a), h(0x3fee733ea0193d40), h(0xbc86428b3546ce13)],
    [h(0x3fd426b7e69ee697), h(0xbc7f09c75705c59f), h(0x3fee5f54b436e9d0), h(0x3c87eb0fd02fc8bc)],
    [h(0x3fd4a00c9b0f3d20), h(0x3c7823ba6bb08ead), h(0x3fee4af14b2a449c), h(0xbc868ca02e8a6833)],
    [h(0x3fd5190ecf68a77a), h(0x3c7b357155eef0f3), h(0x3fee3614b680d6a5), h(0xbc727793aa015237)],
    [h(0x3fd591bc9fa2f597), h(0x3c67c74bac3fe0cb), h(0x3fee20bf49acd6c1), h(0xbc5660aec7ef636b)],
    [h(0x3fd60a1429078775), h(0x3c5b1fd80ba89133), h(0x3fee0af15a03dbce), h(0x3c5fe8e702771ae6)],
    [h(0x3fd682138a38d7f7), h(0xbc7d889202444aad), h(0x3fedf4ab3ebd875e), h(0xbc8e2d8a7e6736c4)],
    [h(0x3fd6f9b8e33a0255), h(0x3c742bc14ee9da0d), h(0x3feddded50f228d6), h(0xbc6e80c8d42ba2bf)],
    [h(0x3fd7710255764214), h(0xbc66ead7314bb6ce), h(0x3fedc6b7eb995912), h(0x3c54b364776dcd35)],
    [h(0x3fd7e7ee03c86d4e), h(0xbc7b63bcdabf5af2), h(0x3fedaf0b6b888e83), h(0x3c8a249e2b5e5cea)],
    [h(0x3fd85e7a12826949), h(0x3c78a40e9b5face0), h(0x3fed96e82f71a9dc), h(0x3c8ff61bd5d2039d)],
    [h(0x3fd8d4a4a774992f), h(0x3c744a02ea766326), h(0x3fed7e4e97e17b4a), h(0xbc63b770352bed94)],
    [h(0x3fd94a6be9f546c5), h(0xbc769ce13e683f58), h(0x3fed653f073e4040), h(0xbc876236434bec37)],
    [h(0x3fd9bfce02e80510), h(0x3c709e39a320b0a4), h(0x3fed4bb9e1c619e0), h(0x3c8f34bb77858f61)],
    [h(0x3fda34c91cc50cca), h(0xbc5a310e3b50cecd), h(0x3fed31bf8d8d7c06), h(0x3c7e60dd3089cbdd)],
    [h(0x3fdaa95b63a09277), h(0xbc66293eb13c0381), h(0x3fed1750727d94f0), h(0x3c80d52b1ec1a48e)],
    [h(0x3fdb1d8305321617), h(0xbc7ae242cb99f519), h(0x3fecfc6cfa52ad9f), h(0x3c88b5b5508f2a0d)],
    [h(0x3fdb913e30dbac43), h(0xbc7e38ad2f6c3ff1), h(0x3fece115909a82e5), h(0x3c81f139bb31109a)],
    [h(0x3fdc048b17b140a3), h(0x3c619fe6757e9fa7), h(0x3fecc54aa2b2972e), h(0x3c64ee162ba83a98)],
    [h(0x3fdc7767ec7fd19e), h(0xbc5eb14d1a3d5826), h(0x3feca90c9fc67d0b), h(0xbc646a81485e3462)],
    [h(0x3fdce9d2e3d4a51f), h(0xbc62fc8a12dae298), h(0x3fec8c5bf8ce1a84), h(0x3c7ab3d1a1590123)],
    [h(0x3fdd5bca34047661), h(0x3c728a44a75fc29c), h(0x3fec6f39208be53b), h(0xbc8741dbfbaadb42)],
    [h(0x3fddcd4c15329c9a), h(0x3c70d4c6e171fd9a), h(0x3fec51a48b8b175e), h(0xbc61bbb43b9aa880)],
    [h(0x3fde3e56c1582a69), h(0xbc50a4821099f88f), h(0x3fec339eb01ddd81), h(0xbc8caaf5ee82c5c0)],
    [h(0x3fdeaee8744b05f0), h(0xbc5789b43c9b027d), h(0x3fec1528065b7d50), h(0xbc8892111312e828)],
    [h(0x3fdf1eff6bc4f97b), h(0x3c717212f8a7525c), h(0x3febf641081e7536), h(0x3c8b7bd71628a9a1)],
    [h(0x3fdf8e99e76abc97), h(0x3c59d950af2d00a3), h(0x3febd6ea310294f5), h(0x3c731bbcc88c109d)],
    [h(0x3fdffdb628d2f57a), h(0x3c6f4a992e905b6a), h(0x3febb723fe630f32), h(0x3c772bd2452d0a39)],
    [h(0x3fe0362939c69955), h(0xbc82d8cd78397b01), h(0x3feb96eeef58840e), h(0x3c545a3cc78fade0)],
    [h(0x3fe06d3686946e5b), h(0x3c83f5ae4538ff1b), h(0x3feb764b84b704c2), h(0xbc8f5848c21b389b)],
    [h(0x3fe0a4021e9e1001), h(0xbc86f643a13914f6), h(0x3feb553a410c104e), h(0x3c58ff7947027a15)],
    [h(0x3fe0da8b26b5672e), h(0xbc8a58def0bee909), h(0x3feb33bba89c8948), h(0x3c8ea6a51d1f6ca9)],
    [h(0x3fe110d0c4b69c3b), h(0x3c8d918998809981), h(0x3feb11d04162a4c6), h(0x3c71dd561efbc0c2)],
    [h(0x3fe146d21f8b7f82), h(0x3c7bf9535e2739a8), h(0x3feaef78930bd275), h(0xbc7f836279746f94)],
    [h(0x3fe17c8e5f2eedb0), h(0x3c635e57102e2488), h(0x3feaccb526f69de5), h(0x3c88fb6a8dd6b6cc)],
    [h(0x3fe1b204acb02fdd), h(0xbc5f190c70cbb5fe), h(0x3feaa98688308913), h(0xbc0b83d607cd5072)],
    [h(0x3fe1e7343236574c), h(0x3c722a3fa4f41d5a), h(0x3fea85ed4373e02d), h(0x3c69be06385ec792)],
    [h(0x3fe21c1c1b0394cf), h(0x3c5e5b324b23aa31), h(0x3fea61e9e72586af), h(0x3c858330e2fd453f)],
    [h(0x3fe250bb93788bbb), h(0x3c7ea3d02457bcce), h(0x3fea3d7d0352bdcf), h(0xbc868dbaeca19669)],
    [h(0x3fe28511c917a067), h(0xbc801df1d9a16b70), h(0x3fea18a729aee445), h(0x3c395e25736c0357)],
    [h(0x3fe2b91dea88421e), h(0xbc8fa371db216ab0), h(0x3fe9f368ed912f85), h(0xbc81d200c5791606)],
    [h(0x3fe2ecdf279a3082), h(0x3c8d3557e0e7e37e), h(0x3fe9cdc2e3f25e5c), h(0x3c83f99112993f62)],
    [h(0x3fe32054b148bc4f), h(0x3c8f6b42095a135b), h(0x3fe9a7b5a36a6514), h(0x3c8722cfcc9fa7a9)],
    [h(0x3fe3537db9be0367), h(0x3c6b327e7af040f0), h(0x3fe98141c42e1310), h(0x3c8d1ff80488f08d)],
    [h(0x3fe386597456282b), h(0xbc710fada93b07a8), h(0x3fe95a67e00cb1fd), h(0xbc80befda21f862d)],
    [h(0x3fe3b8e715a2840a), h(0xbc797653a7d2f07a), h(0x3fe93328926d9e92), h(0xbc8bb77003600cda)],
    [h(0x3fe3eb25d36cd53a), h(0xbc5be570e1570fc0), h(0x3fe90b84784ddaf7), h(0xbc70feb10ab93b87)],
    [h(0x3fe41d14e4ba6790), h(0x3c84608fd287ecf5), h(0x3fe8e37c303d9ad1), h(0xbc6463a4b53d4bf8)],
    [h(0x3fe44eb381cf386b), h(0xbc83ed6c1e6a5505), h(0x3fe8bb105a5dc900), h(0x3c8863e03e9474c1)],
    [h(0x3fe48000e431159f), h(0xbc8b194a7463ed10), h(0x3fe89241985d871f), h(0x3c8c48d9c413ed84)],
    [h(0x3fe4b0fc46aab761), h(0x3c20da05738cc59c), h(0x3fe869108d77a6c6), h(0x3c7338ffe2bfe9dd)],
    [h(0x3fe4e1a4e54ed51b), h(0xbc8a492f89b7c76a), h(0x3fe83f7dde701ca0), h(0xbc4152cf609bc6e8)],
    [h(0x3fe511f9fd7b351c), h(0xbc85c0e861c48831), h(0x3fe8158a31916d5d), h(0xbc6de8b90b8228de)],
    [h(0x3fe541facddbb724), h(0x3c7232c28520d391), h(0x3fe7eb362eaa1488), h(0x3c5a1d65a4a5959f)],
    [h(0x3fe571a6966d59b3), h(0x3c5c843b4d0fb197), h(0x3fe7c0827f09e54f), h(0xbc6c73d6d72aee68)],
    [h(0x3fe5a0fc98813a12), h(0xbc8d82e2b7d4227b), h(0x3fe7956fcd7f6543), h(0xbc8ab276e9d45ae4)],
    [h(0x3fe5cffc16bf8f0d), h(0x3c896cb370eb578a), h(0x3fe769fec655211f), h(0xbc6827d5cf8c68c5)],
    [h(0x3fe5fea4552a9e57), h(0x3c80b6cef7ee20b7), h(0x3fe73e30174efba1), h(0xbc65d3ae3d94ad5f)],
    [h(0x3fe62cf49921ac79), h(0xbc8edd9855b6241a), h(0x3fe712046fa77678), h(0x3c8425b0a5029c81)],
    [h(0x3fe65aec2963e755), h(0x3c8126f96b71053c), h(0x3fe6e57c800cf55e), h(0x3c860286dedbd0a6)],
    [h(0x3fe6888a4e134b2f), h(0xbc86b7d37644d5e6), h(0x3fe6b898fa9efb5d), h(0x3c715ac786ccf4b2)],
    [h(0x3fe6b5ce50b7821a), h(0xbc65d5158f702e0f), h(0x3fe68b5a92eb6253), h(0xbc89a91ad985f89c)],
    [h(0x3fe6e2b77c40bde1), h(0xbc70e729857fad53), h(0x3fe65dc1fdeb8cba), h(0xbc597c1b47337c77)],
    [h(0x3fe70f451d0a8c40), h(0x3c697ede3885770d), h(0x3fe62fcff20191c7), h(0x3c6d9143895756ef)],
    [h(0x3fe73b7680dea578), h(0xbc72248306dc12a2), h(0x3fe6018526f563df), h(0x3c846ca5e0e432d0)],
    [h(0x3fe7674af6f7b524), h(0x3c7e9d3f94ac84a8), h(0x3fe5d2e255f1f17a), h(0x3c80314104c8892b)],
    [h(0x3fe792c1d0041d52), h(0xbc8abf05eeb354eb), h(0x3fe5a3e839824077), h(0x3c8428aa2759be62)],
    [h(0x3fe7bdda5e28b3c2), h(0x3c4ad1197ccd0392), h(0x3fe574978d8e83f2), h(0x3c8f4714af282d23)],
    [h(0x3fe7e893f5037959), h(0x3c80eefbaa650c4c), h(0x3fe544f10f592ca5), h(0xbc8e7ae8e6c7a62f)],
    [h(0x3fe812ede9ae4ba4), h(0xbc87830adf402dda), h(0x3fe514f57d7bf3da), h(0x3c747a108073c259)],
];

/// `|x|`'s rest from its nearest multiple `k/128` and the table's row for `k`.
#[inline(always)]
fn split(ax: f64) -> (f64, [f64; 4]) {
    let u = ax + BIG;
    let k = u.to_bits() as u32 as usize;
    (ax - (u - BIG), TABLE[k])
}

/// The sine of `x + dx`, `|x| < 0.126`, by its Taylor polynomial (glibc's `TAYLOR_SIN`).
#[inline(always)]
fn taylor_sin(x: f64, dx: f64) -> f64 {
    let xx = x * x;
    let mut p = xx.mul_add(S5, S4);
    p = xx.mul_add(p, S3);
    p = xx.mul_add(p, S2);
    p = xx.mul_add(p, S1);
    let t = p.mul_add(x, -(0.5 * dx));
    x + xx.mul_add(t, dx)
}

/// The sine of `x + dx`, `|x| < 0.855469` (glibc's `do_sin`).
#[inline(always)]
fn do_sin(x: f64, dx: f64) -> f64 {
    if x.abs() < 0.126 {
        return taylor_sin(x, dx);
    }
    let dx = if x <= 0.0 { -dx } else { dx };
    let (r, [sn, ssn, cs, ccs]) = split(x.abs());
    let xx = r * r;
    let s = r + (xx * r).mul_add(xx.mul_add(SN5, SN3), dx);
    let c = dx.mul_add(r, xx * xx.mul_add(CS6, CS4).mul_add(xx, CS2));
    let cor = s.mul_add(cs, (-c).mul_add(sn, s.mul_add(ccs, ssn)));
    (sn + cor).copysign(x)
}

/// The cosine of `x + dx`, `|x| < 0.855469` (glibc's `do_cos`).
#[inline(always)]
fn do_cos(x: f64, dx: f64) -> f64 {
    let dx = if x < 0.0 { -dx } else { dx };
    let (r, [sn, ssn, cs, ccs]) = split(x.abs());
    let r = r + dx;
    let xx = r * r;
    let s = (r * xx).mul_add(xx.mul_add(SN5, SN3), r);
    let c = xx * xx.mul_add(CS6, CS4).mul_add(xx, CS2);
    let cor = (-s).mul_add(sn, (-cs).mul_add(c, (-s).mul_add(ssn, ccs)));
    cs + cor
}

/// `(sin x, cos x)`, glibc's to the bit.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let k = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;
    if k < 0x4003_68fd {
        if k < 0x3e40_0000 {
            // |x| < 2^-27.
            return (x, 1.0);
        }
        if k < 0x3feb_6000 {
            // |x| < 0.855469.
            return (do_sin(x, 0.0), do_cos(x, 0.0));
        }
        // |x| < 2.426265: a = π/2 − |x| as a + da.
        let y = HP0 - x.abs();
        let a = y + HP1;
        let da = (y - a) + HP1;
        return (do_cos(a, da).copysign(x), do_sin(a, da));
    }
    if k < 0x4199_21fb {
        // |x| < 105414350: x = n π/2 + a + da.
        let t = x.mul_add(HPINV, TOINT);
        let xn = t - TOINT;
        let n = t.to_bits() & 3;
        let y = (-xn).mul_add(MP2, (-xn).mul_add(MP1, x));
        let t2 = (-xn).mul_add(PP3, y);
        let da = (-xn).mul_add(PP3, y - t2);
        let a = (-xn).mul_add(PP4, t2);
        let da = da + (-xn).mul_add(PP4, t2 - a);
        let (a, da) = if n == 1 || n == 2 { (-a, -da) } else { (a, da) };
        let s = do_sin(a, da);
        let c = do_cos(a, da);
        let c = if n & 2 != 0 { -c } else { c };
        return if n & 1 == 1 { (c, s) } else { (s, c) };
    }
    (x.sin(), x.cos())
}

/// [`sin_cos`] of four numbers: `(sin, cos)` of each, the same bits as one at a time. Four
/// angles with `2^-27 ≤ |x| < 0.855469` (the robot's, nearly always) go through one AVX2
/// pass, each lane the scalar operations (the sine's Taylor and table forms both computed
/// and one kept); any other set one at a time.
#[inline]
pub fn sin_cos4(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ))]
    if x.iter().all(|v| {
        let k = (v.to_bits() >> 32) as u32 & 0x7fff_ffff;
        (0x3e40_0000..0x3feb_6000).contains(&k)
    }) {
        // SAFETY: this build's target has AVX2 and FMA (the cfg), which the function needs.
        return unsafe { sin_cos4_avx2(x) };
    }
    let (mut s, mut c) = ([0.0; 4], [0.0; 4]);
    for l in 0..4 {
        (s[l], c[l]) = sin_cos(x[l]);
    }
    (s, c)
}

/// [`sin_cos4`]'s vector pass for `2^-27 ≤ |x| < 0.855469` in every lane: [`do_sin`] and
/// [`do_cos`] of `(x, 0)` lane by lane, fused where they fuse.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
#[target_feature(enable = "avx2,fma")]
fn sin_cos4_avx2(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    use std::arch::x86_64::{
        _CMP_LE_OQ, _CMP_LT_OQ, _mm256_add_pd, _mm256_and_pd, _mm256_andnot_pd, _mm256_blendv_pd,
        _mm256_cmp_pd, _mm256_fmadd_pd, _mm256_fnmadd_pd, _mm256_loadu_pd, _mm256_mul_pd,
        _mm256_or_pd, _mm256_permute2f128_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_storeu_pd,
        _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
    };
    let b = _mm256_set1_pd;
    // SAFETY: `x` holds four f64, the load's width; unaligned loads allowed.
    let x = unsafe { _mm256_loadu_pd(x.as_ptr()) };
    let sign = b(-0.0);
    let ax = _mm256_andnot_pd(sign, x);
    let zero = _mm256_setzero_pd();
    // The table's row k = round(128 |x|) and the rest r (split); the four rows loaded
    // whole and transposed into the vectors of sn, ssn, cs and ccs.
    let u = _mm256_add_pd(ax, b(BIG));
    let r = _mm256_sub_pd(ax, _mm256_sub_pd(u, b(BIG)));
    let mut ub = [0.0; 4];
    // SAFETY: `ub` holds four f64, the store's width.
    unsafe { _mm256_storeu_pd(ub.as_mut_ptr(), u) };
    // SAFETY: k < 110 in every lane (|x| < 0.855469 + 1/256): a row of the table.
    let [r0, r1, r2, r3] = ub.map(|u| unsafe {
        _mm256_loadu_pd(TABLE.get_unchecked(u.to_bits() as u32 as usize).as_ptr())
    });
    let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
    let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
    let sn = _mm256_permute2f128_pd::<0x20>(t0, t2);
    let ssn = _mm256_permute2f128_pd::<0x20>(t1, t3);
    let cs = _mm256_permute2f128_pd::<0x31>(t0, t2);
    let ccs = _mm256_permute2f128_pd::<0x31>(t1, t3);
    // do_sin(x, 0), Taylor form.
    let xx = _mm256_mul_pd(x, x);
    let mut p = _mm256_fmadd_pd(xx, b(S5), b(S4));
    p = _mm256_fmadd_pd(xx, p, b(S3));
    p = _mm256_fmadd_pd(xx, p, b(S2));
    p = _mm256_fmadd_pd(xx, p, b(S1));
    let t = _mm256_fmadd_pd(p, x, b(-(0.5 * 0.0)));
    let taylor = _mm256_add_pd(x, _mm256_fmadd_pd(xx, t, zero));
    // do_sin(x, 0), table form: dx = −0 where x ≤ 0.
    let dx = _mm256_blendv_pd(zero, sign, _mm256_cmp_pd::<_CMP_LE_OQ>(x, zero));
    let rr = _mm256_mul_pd(r, r);
    let s = _mm256_add_pd(
        r,
        _mm256_fmadd_pd(
            _mm256_mul_pd(rr, r),
            _mm256_fmadd_pd(rr, b(SN5), b(SN3)),
            dx,
        ),
    );
    let cpoly = _mm256_fmadd_pd(_mm256_fmadd_pd(rr, b(CS6), b(CS4)), rr, b(CS2));
    let c = _mm256_fmadd_pd(dx, r, _mm256_mul_pd(rr, cpoly));
    let cor = _mm256_fmadd_pd(s, cs, _mm256_fnmadd_pd(c, sn, _mm256_fmadd_pd(s, ccs, ssn)));
    let sum = _mm256_add_pd(sn, cor);
    let table = _mm256_or_pd(_mm256_andnot_pd(sign, sum), _mm256_and_pd(sign, x));
    let small = _mm256_cmp_pd::<_CMP_LT_OQ>(ax, b(0.126));
    let sin = _mm256_blendv_pd(table, taylor, small);
    // do_cos(x, 0): dx = −0 where x < 0.
    let dx = _mm256_blendv_pd(zero, sign, _mm256_cmp_pd::<_CMP_LT_OQ>(x, zero));
    let r = _mm256_add_pd(r, dx);
    let rr = _mm256_mul_pd(r, r);
    let s = _mm256_fmadd_pd(_mm256_mul_pd(r, rr), _mm256_fmadd_pd(rr, b(SN5), b(SN3)), r);
    let c = _mm256_mul_pd(
        rr,
        _mm256_fmadd_pd(_mm256_fmadd_pd(rr, b(CS6), b(CS4)), rr, b(CS2)),
    );
    let cor = _mm256_fnmadd_pd(
        s,
        sn,
        _mm256_fnmadd_pd(cs, c, _mm256_fnmadd_pd(s, ssn, ccs)),
    );
    let cos = _mm256_add_pd(cs, cor);
    let (mut so, mut co) = ([0.0; 4], [0.0; 4]);
    // SAFETY: each array holds four f64, the store's width; unaligned stores allowed.
    unsafe {
        _mm256_storeu_pd(so.as_mut_ptr(), sin);
        _mm256_storeu_pd(co.as_mut_ptr(), cos);
    }
    (so, co)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(x, sin x, cos x)` by glibc 2.36's `sincos` on x86-64 with FMA: every branch, and
    /// angles where glibc's result is not the nearest double (so that a correctly rounded
    /// libm, or a glibc of another algorithm, would not give them all).
    #[rustfmt::skip]
    const GLIBC: [(u64, u64, u64); 39] = [
        (0x3e112e0be826d695, 0x3e112e0be826d695, 0x3ff0000000000000),
        (0xbdf49da7e361ce4c, 0xbdf49da7e361ce4c, 0x3ff0000000000000),
        (0x3fa999999999999a, 0x3fa996dea2ff643c, 0x3feff5c31b289258),
        (0xbfb999999999999a, 0xbfb98eaecb8bcb2c, 0x3fefd712f9a817c1),
        (0x3fc02070b8cfbfc6, 0x3fc01586e0b2a1a7, 0x3fefbf1174907246),
        (0x3fd3333333333333, 0x3fd2e9cd95baba33, 0x3fee921dd42f09ba),
        (0xbfe6666666666666, 0xbfe49d6e694619b8, 0x3fe87996529f9d93),
        (0x3feb5c28f5c28f5c, 0x3fe82571e7e9f221, 0x3fe4ffbdf5cb74c1),
        (0x3feccccccccccccd, 0x3fe91103985da841, 0x3fe3e43a9692e21c),
        (0xbff4cccccccccccd, 0xbfeed577f9c51e4b, 0x3fd11eb3682a4c5f),
        (0x4000000000000000, 0x3fed18f6ead1b446, 0xbfdaa22657537205),
        (0x4003333333333333, 0x3fe59d64f5c3d19b, 0xbfe798bab490d185),
        (0x4004000000000000, 0x3fe326af0dcfcab1, 0xbfe9a2f7ef858b7d),
        (0xc008cccccccccccd, 0xbfa54a0f8298102e, 0xbfeff8ea4756a624),
        (0x4024000000000000, 0xbfe1689ef5f34f52, 0xbfead9ac890c6b1f),
        (0x4059000000000000, 0xbfe03425b78c4db8, 0x3feb981dbf665fdf),
        (0xc0c3880000000000, 0x3fd38f2fa75d9289, 0xbfee780e88ec4409),
        (0x416312d000000000, 0x3fdaea414a8a3352, 0xbfed085be7a8f4a1),
        (0x4197d78400000000, 0x3fedcffca623a20b, 0xbfd741b388a8c029),
        (0xc1cdcd6500000000, 0xbfe1778cae83c69b, 0x3feacff8c7364234),
        (0x7e37e43c8800759c, 0xbfea2c16b010e385, 0xbfe2699022adc4c1),
        (0x0000000000000000, 0x0000000000000000, 0x3ff0000000000000),
        (0x8000000000000000, 0x8000000000000000, 0x3ff0000000000000),
        (0x4006c4862820ab24, 0x3fd2a569f6b9b64a, 0xbfee9c9cc6265d11),
        (0x4004fce65286d7b4, 0x3fdfb1f2601f1260, 0xbfebccde94f49ad0),
        (0xc00245503a26036d, 0xbfe8343201ad5bd2, 0xbfe4eebbd69ad0bc),
        (0x400808b531cc2934, 0x3fc1863fa92eb8ca, 0xbfefb2dc4f3f8007),
        (0xc004078108abdb00, 0xbfe30e9a8bebd5a8, 0xbfe9b4e3635f99bf),
        (0xbfca694111448e30, 0xbfca396124919446, 0x3fef523b0adf7929),
        (0xc006bb5de3be3e2d, 0xbfd2eb723a737f18, 0xbfee91dcc1b16efc),
        (0xbfd76582f7a86130, 0xbfd6e0fde8a9582c, 0x3fede2abecddfd94),
        (0x4000672293c774a0, 0x3fec63ea97b87e49, 0xbfdd876ec2b0a63c),
        (0x3fe89cca6c8012f8, 0x3fe641ad507cd28f, 0x3fe6fe077ef57058),
        (0x3ff52491fff92e98, 0x3fef029c1ca8a2c2, 0x3fcf96dddbc7b11a),
        (0x3ff24f49a88a11b0, 0x3fed225c72178e48, 0x3fda78ef7884704c),
        (0x3ffc79f2b56a3650, 0x3fef4dc602bfa538, 0xbfca8dff824e01e8),
        (0xbff356ed19a8de24, 0xbfedecdd5fd438aa, 0x3fd6ab73da79a66e),
        (0xbff6d7bd7dedd004, 0xbfefac3cb20bba73, 0x3fc241efcb2e6f88),
        (0xbff5769f22a60eea, 0xbfef298373de804f, 0x3fcd192e0d891b62),
    ];

    fn bits(x: f64) -> (u64, u64) {
        let (s, c) = sin_cos(x);
        (s.to_bits(), c.to_bits())
    }

    #[test]
    fn the_copy_gives_glibcs_numbers() {
        for &(x, s, c) in &GLIBC {
            assert_eq!(bits(f64::from_bits(x)), (s, c), "x = {}", f64::from_bits(x));
        }
    }

    /// Four at a time is one at a time, bit for bit: sets inside the vector pass's range
    /// (around both of its sine's forms and its edges) and sets with a lane outside it.
    #[test]
    fn four_at_a_time_are_one_at_a_time() {
        let mut r = crate::rng::stream(24, &[]);
        let edges = [
            0.126,
            0.855,
            f64::from_bits(0x3feb_5fff_u64 << 32 | 0xffff_ffff),
        ];
        let in_range = |v: f64| (2f64.powi(-27)..0.855469).contains(&v.abs());
        let mut vector = 0;
        for i in 0..400_000 {
            let x: [f64; 4] = std::array::from_fn(|l| match (i + l) % 7 {
                0 => 0.3 * r.normal(),
                1 => 0.9 * (r.uniform() - 0.5),
                2 => 2e-8 * r.normal(),
                3 => edges[i % 3] * (1.0 + 1e-9 * r.normal()),
                4 if i % 13 == 0 => 3.0 * r.normal(),
                _ => 1.7 * (r.uniform() - 0.5),
            });
            vector += usize::from(x.iter().all(|&v| in_range(v)));
            let (s, c) = sin_cos4(x);
            for l in 0..4 {
                assert_eq!(
                    (s[l].to_bits(), c[l].to_bits()),
                    bits(x[l]),
                    "x = {:e}",
                    x[l]
                );
            }
        }
        assert!(
            vector > 100_000,
            "only {vector} sets in the vector pass's range"
        );
    }

    /// The table is `sin(k/128)` and `cos(k/128)` as sums of two doubles: each high part
    /// the nearest double (libm's, within half an ulp), each rest below half its ulp, and
    /// `sin² + cos² = 1` to about 2^-104.
    #[test]
    fn the_table_is_the_sines_and_cosines_of_k_over_128() {
        for (k, &[sn, ssn, cs, ccs]) in TABLE.iter().enumerate() {
            let x = k as f64 / 128.0;
            assert_eq!((sn, cs), (x.sin(), x.cos()), "k = {k}");
            let ulp = |v: f64| f64::from_bits(v.to_bits() + 1) - v;
            assert!(ssn.abs() <= ulp(sn) / 2.0 && ccs.abs() <= ulp(cs) / 2.0);
            // (sn + ssn)² + (cs + ccs)² − 1 with the squares' rounding errors kept and
            // their sum split exactly (Knuth's two-sum; its high part minus 1 is exact).
            let (p1, p2) = (sn * sn, cs * cs);
            let (e1, e2) = (sn.mul_add(sn, -p1), cs.mul_add(cs, -p2));
            let hi = p1 + p2;
            let back = hi - p1;
            let lo = (p1 - (hi - back)) + (p2 - back);
            let one = (hi - 1.0) + (lo + e1 + e2 + 2.0 * (sn * ssn + cs * ccs));
            assert!(one.abs() < 1e-31, "k = {k}: {one:e}");
        }
    }

    /// Where the platform's libm is glibc's (it gives the numbers above), the copy is it
    /// to the bit: at a million angles of the robot's range and beyond, within 2000 ulps
    /// of every branch's edge and of every multiple of 1/256 the table splits at, and
    /// next to multiples of π/2.
    #[test]
    fn the_copy_is_the_platforms_libm_to_the_bit() {
        let libm = |x: f64| (x.sin().to_bits(), x.cos().to_bits());
        if !GLIBC
            .iter()
            .all(|&(x, s, c)| libm(f64::from_bits(x)) == (s, c))
        {
            eprintln!("skipped: this platform's libm is not glibc's sincos");
            return;
        }
        let mut xs = Vec::new();
        let mut r = crate::rng::stream(23, &[]);
        for i in 0..1_000_000 {
            let u = r.uniform();
            xs.push(match i % 5 {
                0 => (u - 0.5) * 8.0,
                1 => (u - 0.5) * 0.3,
                2 => (u - 0.5) * 200.0,
                3 => (u - 0.5) * 2e8,
                _ => 3.0 * r.normal(),
            });
        }
        let mut edges = vec![
            0.126,
            0.0,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
        ];
        edges.extend(
            [0x3feb_6000_u64, 0x4003_68fd, 0x3e40_0000, 0x4199_21fb]
                .map(|hi| f64::from_bits(hi << 32)),
        );
        edges.extend((0..=220).map(|j| j as f64 / 256.0));
        for e in edges {
            for e in [e, -e] {
                let b = e.to_bits() as i64;
                xs.extend((-2000..=2000).map(|d| f64::from_bits((b + d) as u64)));
            }
        }
        for n in 1..20_000 {
            let b = (n as f64 * std::f64::consts::FRAC_PI_2).to_bits() as i64;
            xs.extend((-3..=3).map(|d| f64::from_bits((b + d) as u64)));
        }
        for x in xs {
            assert_eq!(bits(x), libm(x), "x = {x:e} ({:#018x})", x.to_bits());
        }
    }
}
